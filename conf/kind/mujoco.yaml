# @package _global_
# The MuJoCo kind in one choice: `python -m es_atari kind=mujoco game=Hopper` is the long form
# `env=mujoco policy=mlp es=mujoco budget=table1 game=Hopper` (a budget given on the command
# line wins: kind=mujoco budget=humanoid_walk game=Humanoid). Adds no key of its own.
defaults:
  - override /env: mujoco
  - override /policy: mlp
  - override /es: mujoco
  - override /budget: table1
