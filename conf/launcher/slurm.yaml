# @package _global_
# One Slurm job per sweep job (hydra-submitit-launcher; `pip install -e ".[slurm]"`):
#   python -m es_atari +sweep=all_games +launcher=slurm hydra.launcher.partition=<partition>
# Each job uses every core of its node through the process pool.
#
# Preemption and time limits: submitit asks Slurm to send SIGUSR2 `signal_delay_s` seconds
# before the time limit (sbatch --signal=USR2@<delay>; the signal is submitit's default, set by
# $SUBMITIT_PREEMPT_SIGNAL), and on preemption where the cluster sets
# SlurmctldParameters=preempt_send_user_signal. The trainer takes SIGUSR2 as a stop: it finishes
# the generation under way, writes a checkpoint, marks the run interrupted, then hands the
# signal to submitit, which requeues the job (the launcher's checkpoint() resubmits the same
# job, same run directory). The requeued job resumes from that checkpoint, bit-identical to a
# run never stopped. A generation must end within the delay: at the paper's budget one can take
# minutes, so raise signal_delay_s; if the kill comes first, the job resumes from the last
# periodic checkpoint (checkpoint.every), still bit-identical, with those generations redone.
# A sweep submitted again also resumes every unfinished job from its checkpoint.
defaults:
  - override /hydra/launcher: submitit_slurm
hydra:
  launcher:
    cpus_per_task: 32
    tasks_per_node: 1
    nodes: 1
    mem_gb: 32
    timeout_min: 720
    signal_delay_s: 180    # SIGUSR2 this long before the time limit: a local-budget generation
                           # takes seconds, a paper-budget one minutes (docs/tooling.md)
    max_num_timeout: 20    # requeues after a time limit (preemptions are not counted)
    submitit_folder: ${hydra.sweep.dir}/.submitit/%j
backend:
  workers: 32
