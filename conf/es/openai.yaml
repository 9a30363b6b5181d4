# OpenAI-ES. The paper gives no numbers for Atari; these are the reference code's: the ES of
# uber-research/deep-neuroevolution (its Atari configurations, configurations/*.json, and
# es_distributed/es.py, optimizers.py), built on openai/evolution-strategies-starter.
defaults:
  - /schema/es/openai@_here_  # the schema: es_atari/atari/config.py ESConfig
  - _self_
population: 5000             # episodes per generation, 2,500 antithetic pairs (budgets override)
sigma: 0.02                  # reference GPU config; its CPU config has 0.005 (docs/experiments.md
                             # has the runs behind keeping 0.02)
learning_rate: 0.01          # Adam step size (reference)
beta1: 0.9                   # Adam (reference)
beta2: 0.999                 # Adam (reference)
adam_epsilon: 1.0e-08        # Adam (reference; added to sqrt(v) before bias correction)
l2: 0.005                    # weight decay, added to the ascent direction before Adam (reference)
rank_ties: average           # tied returns share their mean rank. The reference's argsort
                             # ("ordinal") gives tied members different weights for no reason,
                             # which adds noise early in Pong, where most returns are -21.
update: openai               # the paper's update (centered ranks, Adam); "ars" is Augmented Random
                             # Search's (es_atari/core/strategy.py), a departure from the paper
top_directions: null         # ars only: the b best pairs kept (null: every pair)
batch_rule: members          # "members": the batch is a function of the config and the returns
                             # (the same on any number of workers); "first_to_finish": the
                             # reference's rule (es_distributed/es.py run_master), the first whole
                             # pairs back, timing's choice, logged and replayed on a resume
                             # (es_atari/core/batches.py; docs/scaling.md has when it pays)
draw: 2.0                    # first_to_finish: the members dealt, as a multiple of es.population
pair_starts: independent     # no-op count at reset: drawn per member ("independent", as in the
                             # reference code) or once per antithetic pair ("shared": common random
                             # numbers); docs/experiments.md, "what a pair's return difference is
                             # made of", has why the reference's choice stays
eval_episodes: 1             # unperturbed-theta episodes per generation, for eval_return_mean
episode_cap:                 # agent steps per training episode (1 step = 4 frames)
  mode: fixed                # reference: a fixed 5,000-step cap; "adaptive" is the paper's
                             # m = ratio x mean episode length of the last generation
  initial: 5000              # reference: 5,000 agent steps (20,000 frames)
  ratio: 2.0                 # paper: m = 2 x mean episode length
  minimum: 100
  maximum: 27000             # 108,000 frames: never longer than the evaluation cap
noise:
  size: 250000000            # 250M float32 (1 GB), the reference code's table
  seed: 123                  # reference code: np.random.RandomState(123)
  # Built once per machine and memory-mapped; $ES_ATARI_CACHE moves it.
  cache_dir: ${oc.env:ES_ATARI_CACHE,"~/.cache/es_atari"}
