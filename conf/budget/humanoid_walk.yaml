# @package _global_
# Humanoid walking on a few cores: Augmented Random Search's recipe for Humanoid (Mania, Guy and
# Recht 2018, "Simple random search provides a competitive approach to reinforcement learning",
# §4.2 and §4.5; its code modestyachts/ARS, code/ars.py and policies.py) inside this package's
# Algorithm 2 (shared noise table, antithetic pairs, only scalars between processes):
#   python -m es_atari env=mujoco policy=mlp es=mujoco budget=humanoid_walk game=Humanoid
# Departures from the paper (arXiv:1703.03864 §4.1), each ARS's for Humanoid-v1:
#   * a linear policy on the normalised observation (ARS's LinearPolicy; here with a bias);
#   * ARS's update, V2-t (es.update=ars): the raw returns, the step scaled by their std, no Adam;
#   * observation statistics from every training rollout (ARS's MeanStdFilter sees every state);
#   * the survival bonus, 5 a step, subtracted from training rewards only (ARS's shift).
# How each value was chosen: docs/mujoco.md, "Humanoid walking on 2 cores".
budget:
  name: humanoid_walk
  frames: 150000000          # timesteps, every rollout counted: ARS's published Humanoid-v1 logs
                             # reach 6,000 at 1.65e7 to 2.9e8 (median 5.9e7); the run stops
                             # earlier once it walks (target_return)
  generations: null
  target_return: 6000        # the paper's and ARS's Humanoid threshold (arXiv:1703.03864 Fig. 1)
policy:
  hidden: []                 # linear: ARS's policy for every MuJoCo task
  ac_noise_std: 0.0          # ARS adds no action noise
es:
  update: ars
  top_directions: 230        # ARS Humanoid-v1: b = N = 230, every direction kept
  population: 460            # N = 230 directions, both signs
  episodes_per_batch: 460    # a batch is exactly the N pairs (ARS: one rollout each way)
  timesteps_per_batch: 1
  wave_episodes: 460         # the batch is the 460, in one map
  sigma: 0.0075              # ARS Humanoid-v1 delta_std (nu)
  learning_rate: 0.02        # ARS Humanoid-v1 step_size (alpha)
  l2: 0.0                    # ARS has no weight decay
  reward_shift: 5.0          # ARS Humanoid-v1 shift: the survival bonus (healthy_reward 5)
  calc_obstat_prob: 1.0      # every training rollout's states update the statistics
  eval_episodes: 2
checkpoint:
  every: 10                  # generations: at most a few minutes of these 2 cores
evaluate:
  episodes: 10               # the final theta, noise-free, 10 episodes of up to 1000 steps
