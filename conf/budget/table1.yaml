# @package _global_
# The paper's Table 1 (arXiv:1703.03864 §4.1, supplement Table 3), one MuJoCo task per run:
#   python -m es_atari env=mujoco policy=mlp es=mujoco budget=table1 game=Hopper
#   python -m es_atari +sweep=mujoco_table1                  # the six tasks x seeds 0, 1, 2
# Timesteps per task (budget.frames: for MuJoCo, frames are timesteps, every rollout counted,
# evaluation rollouts included), from the paper's ES timesteps at the 100% level (Table 3,
# analysis/reference/table3_paper.csv): 1.5x that for the four cheap tasks, so that a -v5 task
# slower than -v1 still has room, and 1.0x for Hopper and Walker2d, which cost most of the
# table's time (docs/mujoco.md, "What Table 1 costs here", has the measured rates and hours).
# A level not reached within these budgets reads "not reached in N timesteps" in the report.
budget:
  name: table1
  frames: ${per_game:${budget.per_game},${game}}   # this task's entry below
  generations: null
  per_game:
    HalfCheetah: 4320000             # 1.5 x 2.88e6
    Hopper: 31600000                 # 1.0 x 3.16e7
    InvertedDoublePendulum: 8085000  # 1.5 x 5.39e6
    InvertedPendulum: 682500         # 1.5 x 4.55e5
    Swimmer: 2085000                 # 1.5 x 1.39e6
    Walker2d: 37900000               # 1.0 x 3.79e7
checkpoint:
  every: 20                  # reference humanoid.json snapshot_freq; a generation is 1-20 s here
evaluate:
  episodes: 10               # the final theta, noise-free, 10 episodes of up to 1000 steps
