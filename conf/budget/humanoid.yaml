# @package _global_
# The paper's headline task, 3D Humanoid walking (arXiv:1703.03864 §4.1, Figure 1: a score of
# 6,000 in 10 minutes on 1,440 CPUs), on gymnasium's Humanoid-v5 (docs/mujoco.md, "Humanoid: the paper's headline task"):
#   python -m es_atari env=mujoco policy=mlp es=mujoco budget=humanoid game=Humanoid
# The policy and ES settings are the reference's, openai/evolution-strategies-starter
# configurations/humanoid.json: 256-256 tanh units (policy.args.hidden_dims), action noise 0.01,
# observation normalisation (calc_obstat_prob 0.01), noise_stdev 0.02, Adam stepsize 0.01,
# l2coeff 0.005, timesteps_per_batch 1e5 (conf/es/mujoco.yaml has the rest). Its
# episodes_per_batch (10,000 episodes, 1e7 timesteps a batch once episodes last 1,000 steps) is
# sized for 1,440 CPUs; the batch here was chosen on 2 cores by the short runs under
# runs/tuning/humanoid-batch/ (docs/mujoco.md, "Humanoid: the batch").
budget:
  name: humanoid
  # Timesteps, every rollout counted (evaluation rollouts included). 1e7 is about 100
  # generations, under an hour on 2 idle cores, so a run finishes within one lent session
  # here; where the walk needs more, raise it (budget.frames=...) and resume as usual.
  frames: 10000000
  generations: null
policy:
  hidden: [256, 256]         # humanoid.json policy.args.hidden_dims
es:
  episodes_per_batch: 100
  timesteps_per_batch: 100000  # humanoid.json timesteps_per_batch
checkpoint:
  every: 5                   # generations: a few minutes of this machine, so an interruption
                             # that gives no time to checkpoint costs little
evaluate:
  episodes: 10               # the final theta, noise-free, 10 episodes of up to 1000 steps
