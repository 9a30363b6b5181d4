# @package _global_
# Seeds only, for one game (the config's game, Pong by default): python -m es_atari +sweep=seeds
# game=Breakout. Five seeds, as many as the 95% intervals of the report want at the least.
hydra:
  mode: MULTIRUN
  sweep:
    dir: runs/sweeps/seeds/${budget.name}
    subdir: ${slug:${game}}/seed=${seed}
  sweeper:
    params:
      seed: 0,1,2,3,4
