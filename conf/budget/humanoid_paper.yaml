# @package _global_
# Humanoid at the reference's own settings, carried to the end: openai/evolution-strategies-starter
# configurations/humanoid.json, all of it, the batch included (episodes_per_batch 10,000 and
# timesteps_per_batch 1e5: a batch ends once both are met). Sized there for 1,440 CPUs
# (arXiv:1703.03864 Figure 1: 6,000 in 10 minutes); on 2 cores it is a run of days, carried across
# machines by its committed checkpoint (docs/mujoco.md, "Humanoid at the paper's settings"):
#   python -m es_atari env=mujoco policy=mlp es=mujoco budget=humanoid_paper game=Humanoid
budget:
  name: humanoid_paper
  frames: 3000000000         # timesteps, every rollout counted; an upper bound, not an estimate:
                             # the run stops once it walks (target_return)
  generations: null
  target_return: 6000        # the paper's Humanoid threshold (arXiv:1703.03864 §4.1, Figure 1)
policy:
  hidden: [256, 256]         # humanoid.json policy.args.hidden_dims
es:
  population: 20000          # the most episodes a batch may hold: 2x episodes_per_batch
  episodes_per_batch: 10000  # humanoid.json episodes_per_batch
  timesteps_per_batch: 100000  # humanoid.json timesteps_per_batch
  wave_episodes: 10000       # a batch of 10,000 episodes (20,000 if 10,000 fall short of the
                             # timesteps): as this run has dealt it from its start
checkpoint:
  every: 1                   # a generation is 10,000 episodes: minutes to an hour here
  keep: 2
evaluate:
  episodes: 10
