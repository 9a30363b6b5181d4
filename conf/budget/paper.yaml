# @package _global_
# The paper's scale: 1 billion training frames, 5,000 episodes per generation (reference code).
budget:
  name: paper
  frames: 1000000000
  generations: null
es:
  population: 5000
  eval_episodes: 50        # reference code evaluates theta on ~1% of episodes (eval_prob 0.01)
checkpoint:
  every: 2                 # a generation at this population takes minutes to hours
