# @package _global_
# The default of `make reproduce`: one workstation (2+ cores), sized for under 2 hours on 2 cores.
# Everything the paper fixes is kept; the population, the episode cap and the frames are scaled
# down. Why each value is what it is, and every run behind it, the losing ones too:
# docs/experiments.md ("Pong: 100M frames", "Pong: the episode-cap test", "Two more games").
budget:
  name: local
  frames: 100000000       # training frames; a larger budget.frames continues a finished run
                          # bit for bit (the budget changes no result)
  generations: null
es:
  population: 40          # 20 antithetic pairs (the reference: 2,500)
  eval_episodes: 2
  episode_cap:
    initial: 1000         # agent steps (4,000 frames), not the reference's 5,000: a score that
                          # is a sum over points still ranks a pair when the game is cut, and a
                          # short cap buys more directions per frame. The per-generation theta
                          # evaluation is cut too. Games whose points come late may want
                          # es.episode_cap.initial=5000.
