#!/usr/bin/env bash
# Table 1 as it was run for runs/results/table1: the six MuJoCo tasks x seeds 0, 1, 2 at the
# `table1` budget (conf/sweep/mujoco_table1.yaml), two jobs at once with one worker each
# (conf/launcher/parallel.yaml: a MuJoCo generation is short, and one worker per job never waits
# for another at a wave's end), in the background at the lowest priority, resumed until every
# job is done (experiments/resume.sh). Each finished run is committed by experiments/collect.py:
#   SWEEP_DIR=/scratch/table1 setsid experiments/table1/run.sh >> table1.out 2>&1 &
#   nice -n 19 .venv/bin/python -m experiments.collect /scratch/table1 runs/results/table1 --watch 300 &
# Stop it with the running jobs checkpointed: experiments/resume.sh says how.
set -u
cd "$(dirname "$0")/../.."
exec experiments/resume.sh +sweep=mujoco_table1 +launcher=parallel
