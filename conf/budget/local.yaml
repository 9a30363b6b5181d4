# @package _global_
# The default of `make reproduce`: one workstation (2+ cores), under 2 hours on 2 cores.
# Everything the paper fixes is kept; the population, the episode cap and the frames are scaled
# down. Measured on 2 cores, Pong (docs/experiments.md has every run, the losing ones too).
budget:
  name: local
  frames: 100000000       # about 100 minutes at the measured 14,000-17,700 frames/s. Pong with
                          # the 1,000-step cap below: seed 1 +15.7 at 60M frames, seed 0 -3.1 at
                          # 60M (a plateau near -2 from 20M) and +8.1 at 100M (113 min). With the
                          # reference's 5,000-step cap, 115M frames left 2 runs of 4 below +1.
                          # A larger budget.frames continues a finished run bit for bit.
  generations: null
es:
  population: 40          # 20 antithetic pairs: more updates per frame than the facts note's
                          # prototype (30 pairs); 40 and 60 were one Pong win each at 115M
  eval_episodes: 2
  episode_cap:
    initial: 1000         # agent steps (4,000 frames), not the reference's 5,000: Pong's score is
                          # a sum over points, so a cut game still ranks the pair, and on the
                          # plateau (2,600-step games) it buys 2.6x the directions per frame.
                          # Measured on Pong, and on Boxing to 29M frames (+19.0;
                          # 4.8 at 10M and 2.8 at 20M with 5,000). The per-generation theta evaluation
                          # is cut too. Games whose points come late (untested) may want
                          # es.episode_cap.initial=5000.
