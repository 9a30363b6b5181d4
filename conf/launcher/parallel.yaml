# @package _global_
# Several sweep jobs at once on one machine (hydra-joblib-launcher), the cores split between
# them: `python -m es_atari +sweep=quick +launcher=parallel` runs 2 jobs of 1 worker each on a
# 2-core machine; on 16 cores, `hydra.launcher.n_jobs=4 backend.workers=4`.
defaults:
  - override /hydra/launcher: joblib
hydra:
  launcher:
    n_jobs: 2
backend:
  workers: 1
