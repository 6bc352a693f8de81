"""The project's experiments: scripts run as modules from the repository root.

    python -m experiments.bench <name> [args]     # speed benchmarks (bench/; --help lists them)
    python -m experiments.paper.figures ...       # the paper's figures (paper/)
    python -m experiments.studies.<name> ...      # ablations, option studies, learning checks (studies/)
    python -m experiments.validate.<name> ...     # validation of envs against their references (validate/)
    bash experiments/gpu/<name>.sh ...            # GPU-box drivers of the above (gpu/)

They import the installed `oc_jax` package and each other as `experiments.<...>`; results/ holds
what they measured (results/README.md).
"""
