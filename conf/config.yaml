# es-atari: one ES training run. `python -m es_atari game=Pong budget=smoke seed=0`
# Every value below and in the groups is documented with its source; the schema is
# es_atari/core/config.py for the groups every kind shares and each kind's config.py
# (es_atari/atari/, es_atari/mujoco/) for its env, policy and es (Hydra refuses unknown keys and
# wrong types); ranges are checked before any work by es_atari.core.validation.validate.
defaults:
  - base_config
  - _self_             # this file's values first, so that the budget presets can override them
  - env: atari
  - policy: a3c_ff
  - es: openai
  - backend: pool
  - budget: local      # presets set several es.*, checkpoint.* and evaluate.* values
  - kind: atari        # kind=mujoco picks MuJoCo's env, policy, es and budget (conf/kind/); last,
                       # because a config may override only the groups chosen before it

game: Pong             # a Table 2 name ("Q*Bert", "Montezuma's Revenge") or an ALE id
seed: 0                # seeds theta's initialisation, noise indices, no-ops and the VBN batch

checkpoint:
  every: 10            # generations between checkpoints; one is also written at the start and every exit
  keep: 3              # newest checkpoints kept (a damaged newest one falls back to the next)

# The Table 2 protocol (paper: "averaged over 10 re-runs with up to 30 random initial no-ops";
# the standard 108,000-frame cap of Mnih et al.), run at the end of training and by
# `python -m es_atari.evaluate <run_dir>`.
evaluate:
  at_end: true
  episodes: 10
  noop_max: 30
  max_frames: 108000
  workers: null        # one process per core
  video: false         # true: also write eval_episode0.gif, the first episode
  video_max_steps: 1500  # agent steps in the video (Atari: 100 s of play at 15 a second)

resume:
  allow_config_change: false  # true: resume even though result-changing keys differ

# backend=pool and backend=ray: a worker or an actor alive but silent (stopped, deadlocked,
# swapping, its node unreachable) is taken for hung once it has said nothing for deadline_s
# seconds on a task or a call: killed, counted as a death (backend.max_failures_per_generation),
# its task dealt again. null: deadline_factor times the median of the run's recent answers in
# the same phase (a task, an actor's start, a split, a tell, a checkpoint), at least
# deadline_min_s, and deadline_first_s until the phase's first answer (numba compiles, torch
# loads). Episode lengths differ by orders of magnitude between kinds and budgets, so the run's
# own answers say what is slow for it; a few median answers, so that a hung worker costs little.
backend:
  deadline_s: null
  deadline_factor: 5
  deadline_min_s: 60
  deadline_first_s: 600

hydra:
  job:
    name: train
    chdir: false
  output_subdir: null  # es_atari writes .hydra/ itself, after checking it overwrites no run
  run:
    dir: runs/${now:%Y-%m-%d}/${now:%H-%M-%S}_${slug:${game}}_${budget.name}_seed${seed}
  sweep:
    dir: runs/multirun/${now:%Y-%m-%d}/${now:%H-%M-%S}
    subdir: ${slug:${game}}/seed=${seed}
  job_logging:
    formatters:
      simple:
        format: "[%(asctime)s] %(message)s"
        datefmt: "%H:%M:%S"
