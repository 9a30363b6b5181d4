# @package _global_
# The default of `make reproduce`: one workstation (2+ cores), about 2 hours on 2 cores.
# Everything the paper fixes is kept; only the population and the frames are scaled down.
# Measured on 2 cores (docs/experiments.md). With 60 episodes per generation Pong seed 1 scored
# +8.0 at 115M frames (111 minutes) but seed 0 only -1.5, on a -1 to -4 plateau from 50M frames
# to 130M. With 40 episodes (1.35x the updates per frame) seed 0 broke through at about 104M
# frames and scored +7.4 at 115M, after 119 minutes of training; seed 1 did not leave the
# plateau and scored -0.2 (119 minutes). So 40 against 60 is one win each; 40 stays, as it
# reaches the plateau at least as fast.
# So the budget is 115M frames: at the measured 16,000-17,500 frames/s, the most that fits the
# 2 hours a workstation run should take.
budget:
  name: local
  frames: 115000000
  generations: null
es:
  population: 40          # 20 antithetic pairs: more updates per frame than the facts note's
                          # prototype (30 pairs), which left Pong seed 0 on a plateau; at
                          # 16,500 frames/s a generation takes about 25 s
  eval_episodes: 2
