"""Speed benchmarks, one command: `python -m experiments.bench <name> [args]` (`--help` lists them).

Each module has `main(argv)`; every benchmark reports same-run ratios and writes its rows as they come.
"""
