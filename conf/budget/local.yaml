# @package _global_
# The default of `make reproduce`: one workstation (2+ cores), about 2 hours on 2 cores.
# Everything the paper fixes is kept; only the population and the frames are scaled down.
# Measured on 2 cores (docs/experiments.md), Pong seed 1: -8.3 at 50M frames, -1.9 at 80M, -1.6
# at 90M, -1.3 at 102M, then +8.0 at 115M after 111-113 minutes of training. Seed 0: -1.7 at
# 50M, -1.5 at 115M (111 minutes; on a -1 to -4 plateau from 50M on).
# So the budget is 115M frames: about 1.9 hours at the measured 16,000-18,500 frames/s, the most
# that fits the 2 hours a workstation run should take.
budget:
  name: local
  frames: 115000000
  generations: null
es:
  population: 60          # 30 antithetic pairs: the facts note's 2-core prototype learned Pong
                          # with it; at 16,500 frames/s a generation takes about 30 s
  eval_episodes: 2
