# @package _global_
# A small sweep for quick checks: five games on which ES's paper score is far above random play
# (ES FF 1 hour vs the no-op random score: Pong 21.0 vs -20.7, Boxing 49.8 vs 0.1, Freeway
# 31.0 vs 0.0, Kangaroo 11,200 vs 52, Atlantis 1,267,410 vs 12,850), seed 0.
hydra:
  mode: MULTIRUN
  sweep:
    dir: runs/sweeps/quick/${budget.name}
    subdir: ${slug:${game}}/seed=${seed}
  sweeper:
    params:
      game: Pong,Boxing,Freeway,Kangaroo,Atlantis
      seed: "0"
