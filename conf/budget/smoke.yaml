# @package _global_
# First contact and tests: 3 generations of 8 short episodes, well under 2 minutes on 2 cores.
# Not a learning run: it shows the whole pipeline works.
budget:
  name: smoke
  frames: 1000000000
  generations: 3
es:
  population: 8
  eval_episodes: 1
  episode_cap:
    initial: 150           # agent steps: a few seconds of play
    minimum: 50
  noise:
    size: 4000000          # 16 MB: a table that holds one perturbation is enough to test with
checkpoint:
  every: 1
evaluate:                  # shortened: not the Table 2 protocol (eval.json records it)
  episodes: 2
  max_frames: 2000
policy:
  reference_keep_prob: 0.1 # collect the 128 frames from ~5k random-play frames, not ~50k
