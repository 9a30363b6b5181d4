game: Seaquest
seed: 0
env:
  frame_skip: 4
  noop_max: 30
  screen_size: 84
  frame_stack: 4
  fire_reset: true
  max_episode_frames: 108000
  repeat_action_probability: 0.0
policy:
  name: a3c_ff
  padding: same
  vbn_epsilon: 0.001
  reference_batch_size: 128
  reference_keep_prob: 0.01
  forward: numba
  refresh_every: 100
es:
  population: 100
  sigma: 0.02
  learning_rate: 0.01
  beta1: 0.9
  beta2: 0.999
  adam_epsilon: 1.0e-08
  l2: 0.005
  rank_ties: average
  update: openai
  top_directions: null
  eval_episodes: 1
  episode_cap:
    mode: fixed
    initial: 5000
    ratio: 2.0
    minimum: 100
    maximum: 27000
  noise:
    size: 250000000
    seed: 123
    cache_dir: ~/.cache/es_atari
  pair_starts: independent
budget:
  name: paper_lengths
  frames: 1000000000
  generations: 3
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
  at_end: false
  episodes: 10
  noop_max: 30
  max_frames: 108000
  workers: null
  video: false
  video_max_steps: 1500
resume:
  allow_config_change: false
