game: Pendulum
seed: 0
env:
  kind: classic
  max_episode_steps: null
policy:
  name: classic_mlp
  hidden:
  - 16
  ac_noise_std: 0.0
es:
  population: 40
  sigma: 0.05
  learning_rate: 0.03
  beta1: 0.9
  beta2: 0.999
  adam_epsilon: 1.0e-08
  l2: 0.005
  rank_ties: ordinal
  update: openai
  top_directions: null
  eval_episodes: 2
  episode_cap:
    mode: fixed
    initial: 500
    ratio: 2.0
    minimum: 1
    maximum: 500
  noise:
    size: 10000000
    seed: 123
    cache_dir: ~/.cache/es_atari
  calc_obstat_prob: 0.1
budget:
  name: classic
  frames: 10000000
  generations: 50
  target_return: null
  per_game: {}
backend:
  name: pool
  workers: null
  max_failures_per_generation: 3
  address: null
  actors: null
  cpus_per_actor: 1.0
  replicas_per_actor: 1
  deadline_s: null
  deadline_factor: 10.0
  deadline_min_s: 60.0
  deadline_first_s: 600.0
checkpoint:
  every: 10
  keep: 3
evaluate:
  at_end: true
  episodes: 10
  noop_max: 30
  max_frames: 108000
  workers: null
  video: false
  video_max_steps: 1500
resume:
  allow_config_change: false
