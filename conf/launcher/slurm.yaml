# @package _global_
# One Slurm job per sweep job (hydra-submitit-launcher; `pip install -e ".[slurm]"`):
#   python -m es_atari +sweep=all_games +launcher=slurm hydra.launcher.partition=<partition>
# Each job uses every core of its node through the process pool. Pre-empted or timed-out jobs
# resume from their checkpoints when the same sweep is submitted again.
defaults:
  - override /hydra/launcher: submitit_slurm
hydra:
  launcher:
    cpus_per_task: 32
    tasks_per_node: 1
    nodes: 1
    mem_gb: 32
    timeout_min: 720
    submitit_folder: ${hydra.sweep.dir}/.submitit/%j
backend:
  workers: 32
