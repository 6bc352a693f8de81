"""The paper's figures (figures.py) and its Stable-Baselines3 PPO baseline (sb3_ppo.py)."""
