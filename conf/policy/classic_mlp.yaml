# The classic-control kind's policy: the paper's MLP (es_atari/blocks/mlp.py: tanh hidden units,
# normc initialisation, input clip((obs - mean) / std, -5, 5)), sized for tasks of 3-6
# observations; a discrete task plays the argmax of its outputs.
defaults:
  - /schema/policy/classic_mlp@_here_  # the schema: es_atari/classic/config.py
  - _self_
name: classic_mlp
hidden: [16]          # one small hidden layer: these tasks need no more
ac_noise_std: 0.0     # no action noise: ES explores in parameter space (paper §2)
