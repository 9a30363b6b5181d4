# @package _global_
# The default of `make reproduce`: one workstation (2+ cores), about 1 hour on 2 cores.
# Everything the paper fixes is kept; the population, the episode cap and the frames are scaled
# down. Measured on 2 cores, Pong (docs/experiments.md has every run, the losing ones too).
budget:
  name: local
  frames: 60000000        # about 62 minutes at the measured 14,000-17,000 frames/s. With the
                          # reference's 5,000-step cap, 115M frames (2 hours) left 2 runs of 4
                          # on a plateau near 0; with the 1,000-step cap below, seed 1 was past
                          # it by 40M frames (+15.7 at 60M), seed 0 on one from 20M (-3.1): the
                          # same one seed of two in half the time. More frames:
                          # budget.frames=110000000 (2 hours) continues a run bit for bit.
  generations: null
es:
  population: 40          # 20 antithetic pairs: more updates per frame than the facts note's
                          # prototype (30 pairs); 40 and 60 were one Pong win each at 115M
  eval_episodes: 2
  episode_cap:
    initial: 1000         # agent steps (4,000 frames), not the reference's 5,000: Pong's score is
                          # a sum over points, so a cut game still ranks the pair, and on the
                          # plateau (2,600-step games) it buys 2.6x the directions per frame.
                          # Measured on Pong only; the per-generation theta evaluation is cut
                          # too. Games whose points come late want es.episode_cap.initial=5000.
