# @package _global_
# The default of `make reproduce`: one workstation (2+ cores), under 1.5 hours on 2 cores.
# Everything the paper fixes is kept; only the population and the frames are scaled down.
# Measured on 2 cores (docs/experiments.md): with 50M frames Pong scored -1.7 and -8.3 (seeds 0
# and 1), both still improving, so the budget is 80M frames: about 80 minutes at the measured
# 16,500 frames/s, inside the 2 hours a workstation run should take.
budget:
  name: local
  frames: 80000000
  generations: null
es:
  population: 60          # 30 antithetic pairs: the facts note's 2-core prototype learned Pong
                          # with it; at 16,500 frames/s a generation takes about 30 s
  eval_episodes: 2
