"""Studies: the ablation ladder, options vs PPO, the option-config search, learning checks."""
