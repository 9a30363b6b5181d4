# @package _global_
# Sweep jobs as Ray tasks on an existing cluster (hydra-ray-launcher; `pip install -e ".[ray-launcher]"`):
#   ray start --head                                # or an existing cluster's address
#   python -m es_atari +sweep=all_games +launcher=ray
# Each job uses a process pool on the node Ray places it on; the run directories must be on a
# file system every node shares. Not tested on this project's 2-core machine (no cluster).
defaults:
  - override /hydra/launcher: ray
hydra:
  launcher:
    ray:
      init:
        address: auto
      remote:
        num_cpus: 16
backend:
  workers: 16
