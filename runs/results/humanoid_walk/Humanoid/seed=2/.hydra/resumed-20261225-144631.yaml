game: Humanoid
seed: 2
env:
  kind: mujoco
  max_episode_steps: null
  clip_actions: false
policy:
  name: mlp
  hidden: []
  ac_bins: null
  ac_noise_std: 0.0
es:
  population: 460
  sigma: 0.0075
  learning_rate: 0.02
  beta1: 0.9
  beta2: 0.999
  adam_epsilon: 1.0e-08
  l2: 0.0
  rank_ties: ordinal
  update: ars
  top_directions: 230
  eval_episodes: 2
  episode_cap:
    mode: fixed
    initial: 1000
    ratio: 2.0
    minimum: 1
    maximum: 1000
  noise:
    size: 250000000
    seed: 123
    cache_dir: ~/.cache/es_atari
  episodes_per_batch: 460
  timesteps_per_batch: 1
  wave_episodes: 460
  calc_obstat_prob: 1.0
  reward_shift: 5.0
budget:
  name: humanoid_walk
  frames: 150000000
  generations: null
  target_return: 6000.0
  per_game: {}
backend:
  name: pool
  workers: null
  max_failures_per_generation: 3
  address: null
  actors: null
  cpus_per_actor: 1.0
  replicas_per_actor: 1
  connect_timeout_s: 30.0
  placement: fit
  deadline_s: null
  deadline_factor: 5.0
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
