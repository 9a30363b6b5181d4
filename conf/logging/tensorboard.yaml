# @package _global_
# Live curves in TensorBoard (pip install -e ".[tb]"), off unless asked for:
#   python -m es_atari game=Pong +logging=tensorboard
#   tensorboard --logdir runs/
# Each progress.csv row is also written, as it is written, to <run dir>/<subdir>/ (its training
# frames as the step); progress.csv stays the source of truth. A Hydra callback: it changes no
# result, so a run may be continued with or without it (es_atari/core/tensorboard.py).
hydra:
  callbacks:
    tensorboard:
      _target_: es_atari.core.tensorboard.TensorBoardCallback
      subdir: tensorboard   # event files under each run directory
