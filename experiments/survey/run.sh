#!/usr/bin/env bash
# The survey as it was run for runs/results/survey: one seed of every Table 2 game at the `survey`
# budget, in the background at the lowest priority, resumed until every game is done
# (experiments/resume.sh). Each finished game is committed by experiments/collect.py:
#   SWEEP_DIR=/scratch/survey setsid experiments/survey/run.sh >> survey.out 2>&1 &
#   nice -n 19 .venv/bin/python -m experiments.collect /scratch/survey runs/results/survey --watch 300 &
# Stop it with the running jobs checkpointed: experiments/resume.sh says how.
set -u
cd "$(dirname "$0")/../.."
exec experiments/resume.sh +sweep=all_games budget=survey seed=0
