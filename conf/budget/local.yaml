# @package _global_
# The default of `make reproduce`: one workstation (2+ cores), under 1.5 hours on 2 cores.
# Everything the paper fixes is kept; only the population and the frames are scaled down.
# Measured on 2 cores (docs/experiments.md): Pong seed 1 scored -8.3 at 50M frames and -1.9 at
# 80M, still improving; seed 0 scored -1.7 at 50M. So the budget is 90M frames: about 90 minutes
# at the measured 16,500-18,500 frames/s, inside the 2 hours a workstation run should take.
budget:
  name: local
  frames: 90000000
  generations: null
es:
  population: 60          # 30 antithetic pairs: the facts note's 2-core prototype learned Pong
                          # with it; at 16,500 frames/s a generation takes about 30 s
  eval_episodes: 2
