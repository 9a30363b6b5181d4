# The A3C FF network (Mnih et al. 2016) with virtual batch norm, as the paper states.
defaults:
  - /schema/policy/a3c_ff@_here_  # the schema: es_atari/atari/config.py PolicyConfig
  - _self_
name: a3c_ff
padding: same                # TF "SAME" like the reference code: 1,005,670 parameters for Pong
vbn_epsilon: 0.001           # reference code's batch-norm epsilon (1e-3)
reference_batch_size: 128    # reference code: 128 observations from random play, once per run
reference_keep_prob: 0.01    # reference code keeps each random-play observation with p = 0.01
# How a step's forward is computed (es_atari/atari/kernels.py); both give the network's actions to
# float rounding. numba: incremental from what changed since the last frame, the faster
# (docs/performance.md, "How the policy step got 6x cheaper"); torch: folded weights at batch 1,
# the baseline.
forward: numba
refresh_every: 100           # numba: recompute densely every 100 steps to bound float drift
