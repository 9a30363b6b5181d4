"""Experiments: probes that measure something about a run, built on the package's layers (its
backends, replicas and run directories) but not part of training. Run from the repository root,
e.g. `python -m experiments.pair_noise RUN_DIR`."""
