# ES for the MuJoCo tasks. Paper §4.1 (arXiv:1703.03864): the same hyperparameters for all MuJoCo
# tasks, but it prints none; these are the reference code's, from
# openai/evolution-strategies-starter configurations/humanoid.json (HJ below), es_distributed/es.py
# (ES) and es_distributed/optimizers.py (OPT). The same ES core as Atari (es_atari/core/strategy.py):
# centered ranks, antithetic pairs (ES run_worker), Adam on -g + l2 * theta.
defaults:
  - /schema/es/mujoco@_here_  # the schema: es_atari/mujoco/config.py MujocoESConfig
  - _self_
# The batch. ES run_master ends a batch once BOTH at least episodes_per_batch training episodes
# and timesteps_per_batch training timesteps of this generation have arrived, whichever worker
# sent them. Here a batch is the shortest prefix of the members (antithetic pairs, member order),
# in whole wave_episodes, that meets both minimums, so it is a function of the config and the
# returns, never of the worker count or of timing; it is dealt in as few maps as the lengths
# allow, usually one or two (es_atari/mujoco/kind.py).
episodes_per_batch: 100      # HJ has 10000, which cannot be what Table 1 used: HalfCheetah and
                             # Swimmer episodes always last 1000 steps, so one batch would be 1e7
                             # timesteps, yet Table 3 has ES reaching levels after 1.36e5
                             # (HalfCheetah) and 5.88e5 (Swimmer) timesteps in all. At 100 or
                             # less, timesteps_per_batch is the criterion that ends a batch
                             # (docs/mujoco.md, "Batch size").
timesteps_per_batch: 10000   # HJ has 100000 (training episodes only, as ES). Table 3's ES
                             # timesteps imply the smaller batch: at 1e5, InvertedPendulum's whole
                             # budget is 7 updates and its 25% level (6.25e4 timesteps in Table 3)
                             # comes before the first update; at 1e4 every task's levels come
                             # within reach, and HalfCheetah and Swimmer, whose episodes never
                             # end early, get the same batches either way (docs/mujoco.md,
                             # "Batch size"). budget=humanoid sets HJ's 1e5 for Humanoid
wave_episodes: 20            # a batch is a whole number of these episodes (so it overshoots
                             # the minimums by fewer); the batches of runs that dealt a barrier
                             # every wave_episodes, and so their parameters, stay the same
population: 20000            # the most training episodes a batch may hold: strategy.ask draws
                             # population / 2 noise indices per generation, of which a batch uses
                             # the first. Bounds a batch of very short episodes (100,000
                             # timesteps in 5-step episodes); 20,000 is never reached otherwise
sigma: 0.02                  # HJ config.noise_stdev
learning_rate: 0.01          # HJ optimizer.args.stepsize, optimizer.type "adam"
beta1: 0.9                   # OPT Adam default
beta2: 0.999                 # OPT Adam default
adam_epsilon: 1.0e-08        # OPT Adam default (added to sqrt(v))
l2: 0.005                    # HJ config.l2coeff: the step is Adam(-g + l2 * theta)
rank_ties: ordinal           # ES compute_ranks uses argsort (ties get distinct ranks); with
                             # continuous MuJoCo returns ties are rare, so "average" (the Atari
                             # config's choice) would almost never differ
update: openai               # the paper's update (centered ranks, Adam); "ars" is Augmented Random
                             # Search's V2-t (Mania et al. 2018, Algorithm 1; es_atari/core/
                             # strategy.py), a departure from the paper (budget=humanoid_walk)
top_directions: null         # ars only: the b pairs with the best max(F+, F-) (null: every pair)
batch_rule: members          # "members": the batch is a function of the config and the returns
                             # (the same on any number of workers); "first_to_finish": the
                             # reference's rule (es_distributed/es.py run_master), the first whole
                             # pairs back, timing's choice, logged and replayed on a resume
                             # (es_atari/core/batches.py; docs/scaling.md has when it pays)
draw: 2.0                    # first_to_finish: the members dealt, as a multiple of es.population
reward_shift: 0.0            # subtracted from each step's reward in training rollouts only (ARS's
                             # shift: Humanoid's survival bonus 5, Mania et al. 2018 §4.2);
                             # evaluation and eval_return_mean score the task's own reward
calc_obstat_prob: 0.01       # HJ config.calc_obstat_prob: share of training rollouts whose
                             # observations update the running mean / std (drawn per rollout from
                             # its seeded stream, es_atari/core/streams.py ROLLOUT)
eval_episodes: 2             # unperturbed-theta episodes (no action noise) per generation, for
                             # eval_return_mean, the learning curve behind Table 1. HJ has
                             # eval_prob 0.003 of worker tasks, a random count; a fixed count
                             # keeps every generation's log comparable. Their timesteps count
                             # into the run's timesteps (ES run_master's TimestepsSoFar), not
                             # into the batch's minimums (as ES)
episode_cap:                 # HJ config.episode_cutoff_mode "env_default": the env's own limit
  mode: fixed
  initial: 1000              # 1000 steps, the limit of all six tasks (gym v1 and gymnasium v5)
  ratio: 2.0                 # (adaptive only)
  minimum: 1
  maximum: 1000
noise:
  size: 250000000            # ES SharedNoiseTable: 250M float32, the same table as Atari's
  seed: 123                  # ES SharedNoiseTable: np.random.RandomState(123)
  cache_dir: ${oc.env:ES_ATARI_CACHE,"~/.cache/es_atari"}
