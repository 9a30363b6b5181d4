# Atari preprocessing of Mnih et al. 2015/2016, as the paper says it uses ("the same
# preprocessing ... used by Mnih et al. [2016]", §4.2); Mnih et al. 2015, Methods,
# "Preprocessing"; see es_atari/atari/env.py.
defaults:
  - /schema/env/atari@_here_  # the schema: es_atari/atari/config.py EnvConfig
  - _self_
frame_skip: 4                    # action repeat 4, rewards summed, max of the last two frames
noop_max: 30                     # 1..30 random no-op frames at reset (Mnih et al. 2015)
screen_size: 84                  # grayscale, full frame resized to 84x84 (area interpolation)
frame_stack: 4                   # the last 4 observations
fire_reset: true                 # press FIRE at reset in games that have it (baselines FireReset)
max_episode_frames: 108000       # 30 minutes of play, the standard evaluation cap
repeat_action_probability: 0.0   # no sticky actions (ALE v5 defaults to 0.25: switched off)
