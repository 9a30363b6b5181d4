# The six MuJoCo tasks of the paper's Table 1 (arXiv:1703.03864 §4.1), run by es_atari/mujoco/env.py;
# `game` names the task (HalfCheetah, Hopper, InvertedDoublePendulum, InvertedPendulum, Swimmer,
# Walker2d, or their gymnasium ids). The paper used gym -v1 on MuJoCo 1.31; these are gymnasium's
# -v5 tasks (docs/mujoco.md: what differs and why it matters for scores). The task table (ids,
# and actions binned for Hopper and Swimmer only, the paper's one per-task switch) is
# es_atari/mujoco/tasks.py TASKS. Use with policy=mlp es=mujoco and a MuJoCo budget:
#   python -m es_atari env=mujoco policy=mlp es=mujoco budget=table1 game=Hopper
defaults:
  - /schema/env/mujoco@_here_  # the schema: es_atari/mujoco/config.py MujocoEnvConfig
  - _self_
kind: mujoco
max_episode_steps: null          # null: the env's own limit, 1000 steps for all six (gym v1 had
                                 # 1000 too); reference episode_cutoff_mode "env_default"
                                 # (configurations/humanoid.json)
clip_actions: false              # reference clips nothing (policies.py); MuJoCo clamps controls
                                 # to ctrlrange itself (every v5 model here has ctrllimited)
