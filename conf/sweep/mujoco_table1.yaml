# @package _global_
# The paper's Table 1: the six MuJoCo tasks x 3 seeds (the paper averages 6 re-runs), each at the
# `table1` budget (conf/budget/table1.yaml: timesteps per task, and why the table takes about
# 5 h on 2 cores).
#   python -m es_atari +sweep=mujoco_table1                        # 18 jobs, one after another
#   python -m es_atari +sweep=mujoco_table1 budget=mujoco_smoke    # every task, quickly
#   python -m es_atari +sweep=mujoco_table1 game=Hopper seed=0,1,2,3,4,5
#   python -m es_atari +sweep=mujoco_table1 +launcher=parallel backend.workers=1  # 2 jobs at once
# Jobs land in runs/sweeps/mujoco_table1/<budget>/<Task>/seed=<n>; running the sweep again skips
# finished jobs and resumes the others. Then: python -m analysis runs/sweeps/mujoco_table1
# --out <dir> (Table 1 with the curves).
defaults:
  - override /env: mujoco
  - override /policy: mlp
  - override /es: mujoco
  - override /budget: table1
hydra:
  mode: MULTIRUN
  sweep:
    dir: runs/sweeps/mujoco_table1/${budget.name}
    subdir: ${slug:${game}}/seed=${seed}
  sweeper:
    # Seed by seed, and within a seed the longest task first (conf/budget/table1.yaml: Walker2d
    # and Hopper are 90% of the timesteps): each seed's table is complete before the next seed
    # starts, and side by side (+launcher=parallel) the long jobs do not finish last.
    params:
      seed: 0,1,2
      game: Walker2d,Hopper,InvertedDoublePendulum,HalfCheetah,Swimmer,InvertedPendulum
