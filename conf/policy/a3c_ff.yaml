# The A3C FF network (Mnih et al. 2016) with virtual batch norm, as the paper states.
name: a3c_ff
padding: same                # TF "SAME" like the reference code: 1,005,670 parameters for Pong
vbn_epsilon: 0.001           # reference code's batch-norm epsilon (1e-3)
reference_batch_size: 128    # reference code: 128 observations from random play, once per run
reference_keep_prob: 0.01    # reference code keeps each random-play observation with p = 0.01
