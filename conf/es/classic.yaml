# ES for the classic-control kind: the paper's update (centred ranks, antithetic pairs, Adam;
# es_atari/core/strategy.py) with the reference's MuJoCo values (openai/evolution-strategies-
# starter configurations/humanoid.json) where they carry over, and a batch small enough for
# seconds per generation on one core.
defaults:
  - /schema/es/classic@_here_  # the schema: es_atari/classic/config.py ClassicESConfig
  - _self_
population: 40            # training episodes per generation (20 antithetic pairs)
sigma: 0.05               # a larger perturbation than humanoid.json's 0.02: 100-parameter nets
learning_rate: 0.03
beta1: 0.9
beta2: 0.999
adam_epsilon: 1.0e-08
l2: 0.005                 # humanoid.json l2coeff
rank_ties: ordinal
update: openai
top_directions: null
batch_rule: members          # "members": the batch is a function of the config and the returns
                             # (the same on any number of workers); "first_to_finish": the
                             # reference's rule (es_distributed/es.py run_master), the first whole
                             # pairs back, timing's choice, logged and replayed on a resume
                             # (es_atari/core/batches.py; docs/scaling.md has when it pays)
draw: 2.0                    # first_to_finish: the members dealt, as a multiple of es.population
eval_episodes: 2          # unperturbed-theta episodes per generation (eval_return_mean)
calc_obstat_prob: 0.1     # share of training rollouts that update the statistics
episode_cap:
  mode: fixed
  initial: 500            # steps: the tasks' own limit (Pendulum stops at 200 by itself)
  ratio: 2.0
  minimum: 1
  maximum: 500
noise:
  size: 10000000          # 40 MB: a hundred-parameter network needs no 250M table
  seed: 123               # the reference's SharedNoiseTable seed
  cache_dir: ${oc.env:ES_ATARI_CACHE,"~/.cache/es_atari"}
