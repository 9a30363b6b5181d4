# @package _global_
# First contact and tests for MuJoCo: 3 generations of a few short rollouts, seconds on 2 cores.
# Not a learning run: it shows the whole pipeline works.
#   python -m es_atari env=mujoco policy=mlp es=mujoco budget=mujoco_smoke game=Hopper
budget:
  name: mujoco_smoke
  frames: 1000000000
  generations: 3
es:
  population: 400
  episodes_per_batch: 10
  timesteps_per_batch: 1000  # training timesteps; a wave is 10 episodes of at most 100 steps
  wave_episodes: 10
  eval_episodes: 1
  episode_cap:
    initial: 100             # steps: a fraction of the env's 1000
  noise:
    size: 1000000            # 4 MB: a table that holds one perturbation is enough to test with
checkpoint:
  every: 1
evaluate:
  episodes: 2
  workers: 1               # two short episodes: one process, no pool to start
