# @package _global_
# First contact and tests for the classic-control kind: 3 generations of short rollouts.
#   python -m es_atari kind=classic budget=classic_smoke game=CartPole
budget:
  name: classic_smoke
  frames: 1000000000
  generations: 3
es:
  population: 8
  eval_episodes: 1
  episode_cap:
    initial: 50
  noise:
    size: 100000     # 400 KB: holds one perturbation of the smoke network
checkpoint:
  every: 1
evaluate:
  episodes: 2
  workers: 1
