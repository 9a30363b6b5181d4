# @package _global_
# One seed of every Table 2 game in one working day of an idle 2-core machine: 8M training
# frames a game, sized from the local runs' throughput; the local budget's population and episode
# cap, which put the most tuning games clearly above random play for the same frames. The runs
# behind the choice, the test used, and what a game costs on a slower machine:
# docs/experiments.md ("The survey budget").
#   python -m es_atari +sweep=all_games budget=survey seed=0
budget:
  name: survey
  frames: 8000000         # training frames; a larger budget.frames continues a finished run
  generations: null
es:
  population: 40          # 20 antithetic pairs (the reference: 2,500)
  eval_episodes: 1        # the per-generation theta evaluation: one episode (the learning curve)
  episode_cap:
    initial: 1000         # agent steps (4,000 frames), as the local budget
