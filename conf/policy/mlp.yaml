# The MuJoCo policy, es_atari/blocks/mlp.py. Paper §4.1 (arXiv:1703.03864) and the reference code
# openai/evolution-strategies-starter, es_distributed/policies.py (MujocoPolicy) and
# es_distributed/tf_util.py (dense, normc_initializer). Fixed in the code, as in the reference:
# tanh hidden units, feed-forward (the reference's only connection_type), no virtual batch norm
# (paper §4.1), input clip((obs - mean) / std, -5, 5) (mlp.OB_CLIP), normc(1.0) hidden and
# normc(0.01) output weights and zero biases (es_atari/blocks/mlp.py), and the running statistics' prior
# (sum 0, sumsq and count 1e-2) and std floor sqrt(1e-2) (obstat.py, the reference's RunningStat).
defaults:
  - /schema/policy/mlp@_here_  # the schema: es_atari/mujoco/config.py MLPPolicyConfig
  - _self_
name: mlp
hidden: [64, 64]             # paper §4.1: two hidden layers of 64 units (humanoid.json has
                             # [256, 256], for Humanoid only)
ac_bins: null                # null: per task (es_atari/mujoco/tasks.py TASKS: "uniform:10" for Hopper
                             # and Swimmer, "continuous:" elsewhere, paper §4.1)
ac_noise_std: 0.01           # reference humanoid.json policy.args.ac_noise_std: N(0, 0.01^2)
                             # added to every action of training rollouts, none in evaluation
