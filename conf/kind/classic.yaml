# @package _global_
# The classic-control kind in one choice: `python -m es_atari kind=classic game=CartPole` is
# `env=classic policy=classic_mlp es=classic budget=classic game=CartPole`. Adds no key of its own.
defaults:
  - override /env: classic
  - override /policy: classic_mlp
  - override /es: classic
  - override /budget: classic
