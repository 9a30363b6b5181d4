# gymnasium's classic-control tasks (es_atari/classic/tasks.py TASKS: CartPole-v1, Acrobot-v1,
# Pendulum-v1), a kind of its own: `python -m es_atari kind=classic game=CartPole`.
defaults:
  - /schema/env/classic@_here_  # the schema: es_atari/classic/config.py ClassicEnvConfig
  - _self_
kind: classic
max_episode_steps: null   # null: the task's own TimeLimit (500 steps; Pendulum 200)
