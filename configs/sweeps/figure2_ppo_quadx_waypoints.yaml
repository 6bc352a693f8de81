# Figure 2, our PPO on QuadX-Waypoints, full size: configs/ppo_quadx_twin.yaml (configs/ppo_quadx_waypoints.yaml's
# settings: 1 env, rollout 2048, 1.5M steps) on the JAX twin of PyFlyt's env, 16 seeds in one program.
config: ppo_quadx_twin
seeds: 16
