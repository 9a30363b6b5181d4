#!/usr/bin/env bash
# The survey as it was run for runs/results/survey: one seed of every Table 2 game at the
# `survey` budget, in the background at the lowest priority, resumed until every job is done.
# Hydra's sweep directory makes a rerun skip finished games and resume interrupted ones from
# their checkpoints (conf/sweep/all_games.yaml), so this loop only restarts the sweep after a
# crash of the driver. It stops when the sweep ends (rc 0), when jobs failed (rc 1: each one's
# error is in the log), or when the file $SURVEY_DIR/PAUSE exists.
#   SURVEY_DIR=/scratch/survey experiments/survey/run.sh >> survey.out 2>&1 &
# Stop it, with the running job checkpointed: pkill -f survey/run.sh; pkill -INT -f 'budget=survey'
set -u
cd "$(dirname "$0")/../.."
SURVEY_DIR=${SURVEY_DIR:?set SURVEY_DIR to the sweep directory (outside the checkout)}
PY=${PY:-.venv/bin/python}
GAMES=${GAMES:-$($PY -c 'import yaml; print(yaml.safe_load(open("conf/sweep/all_games.yaml"))["hydra"]["sweeper"]["params"]["game"])')}
while [ ! -e "$SURVEY_DIR/PAUSE" ]; do
  echo "$(date -u +%FT%TZ) sweep starts"
  nice -n 19 "$PY" -m es_atari +sweep=all_games budget=survey seed=0 "game=$GAMES" \
    "hydra.sweep.dir=$SURVEY_DIR"
  rc=$?
  echo "$(date -u +%FT%TZ) sweep ended: rc $rc"
  if [ "$rc" -eq 0 ] || [ "$rc" -eq 1 ]; then break; fi
  sleep 30
done
