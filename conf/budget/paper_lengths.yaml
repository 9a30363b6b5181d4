# @package _global_
# Episode lengths at the `paper` budget's episode settings, for the cluster model's workloads
# (experiments/scaling_workloads.py): the reference's fixed 5,000-step cap (es.episode_cap as in
# es/openai.yaml, which `paper` keeps), with a population sized for this machine. Within a
# generation the lengths' distribution does not depend on how many members draw from it, so 100
# members give its shape at a fiftieth of the cost. Not a learning run: 3 generations from the
# seed's theta, logged with the lengths' quantiles (progress.csv pop_length_*).
#   python -m es_atari budget=paper_lengths game=Pong 'hydra.run.dir="runs/bench/lengths/Pong/seed=0"'
budget:
  name: paper_lengths
  frames: 1000000000
  generations: 3
es:
  population: 100
  eval_episodes: 1
evaluate:
  at_end: false            # the lengths are the product; no Table 2 evaluation
