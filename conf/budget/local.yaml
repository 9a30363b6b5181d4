# @package _global_
# The default of `make reproduce`: one workstation (2+ cores), about 1 to 2 hours.
# Starting point from es-atari-facts.md: a 2-core prototype with 30 antithetic pairs learned
# Pong to a -2.9 evaluation in 60 minutes (33M frames). Everything the paper fixes is kept.
budget:
  name: local
  frames: 50000000
  generations: null
es:
  population: 60          # 30 antithetic pairs (facts note prototype)
  eval_episodes: 2
