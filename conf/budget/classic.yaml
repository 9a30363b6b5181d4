# @package _global_
# A classic-control run to its end: 50 generations, a minute or two on 2 cores for CartPole.
#   python -m es_atari kind=classic game=CartPole
budget:
  name: classic
  frames: 10000000   # timesteps: never the limit at 50 generations
  generations: 50
checkpoint:
  every: 10
evaluate:
  episodes: 10
