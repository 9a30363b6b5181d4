#!/usr/bin/env bash
# Table 1 as it was run for runs/results/table1: the six MuJoCo tasks x seeds 0, 1, 2 at the
# `table1` budget (conf/sweep/mujoco_table1.yaml: seed by seed, the longest task first), one job
# at a time on a pool of every core, in the background at the lowest priority, resumed until
# every job is done (experiments/resume.sh). Each finished run is committed by
# experiments/collect.py:
#   SWEEP_DIR=/scratch/table1 setsid experiments/table1/run.sh >> table1.out 2>&1 &
#   nice -n 19 .venv/bin/python -m experiments.collect /scratch/table1 runs/results/table1 --watch 300 &
# One job on both cores rather than two jobs side by side (+launcher=parallel, 1.01-1.15x the
# steps/s here: docs/mujoco.md) because a job then finishes in half the wall time: a machine that
# is only lent for some hours loses at most one unfinished job, and the longest (Walker2d, about
# 1 h on 2 cores) fits. Extra arguments go to the sweep, e.g. `seed=1` or `+launcher=parallel`.
# Stop it with the running job checkpointed: experiments/resume.sh says how.
set -u
cd "$(dirname "$0")/../.."
exec experiments/resume.sh +sweep=mujoco_table1 "$@"
