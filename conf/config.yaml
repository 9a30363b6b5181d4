# es-atari: one ES training run. `python -m es_atari game=Pong budget=smoke seed=0`
# Every value below and in the groups is documented with its source; the schema is
# es_atari/config.py (Hydra refuses unknown keys and wrong types), ranges are checked before any
# work by es_atari.config.validate.
defaults:
  - base_config
  - env: atari
  - policy: a3c_ff
  - es: openai
  - backend: pool
  - budget: local      # presets set several es.* values; they come after es so they win
  - _self_

game: Pong             # a Table 2 name ("Q*Bert", "Montezuma's Revenge") or an ALE id
seed: 0                # seeds theta's initialisation, noise indices, no-ops and the VBN batch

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
