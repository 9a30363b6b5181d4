#!/usr/bin/env bash
# Run a sweep in the background at the lowest priority, and start it again until it ends: Hydra's
# sweep directory makes a rerun skip finished jobs and resume interrupted ones from their
# checkpoints, so this loop only restarts the sweep after a crash of its driver. It stops when the
# sweep ends (rc 0), when jobs failed (rc 1: each one's error is in its log), or when the file
# $SWEEP_DIR/PAUSE exists (it is removed when this starts). The arguments are the sweep's:
#   SWEEP_DIR=/scratch/survey setsid experiments/resume.sh +sweep=all_games budget=survey seed=0
# experiments/survey/run.sh and experiments/table1/run.sh are the two it was used for. To stop
# it with every running job checkpointed, press Ctrl-C as a terminal would, to the whole process
# group (started with setsid, the group's id is this script's pid), after asking for no restart:
#   touch $SWEEP_DIR/PAUSE; kill -INT -- -$(pgrep -of experiments/resume.sh)
set -u
cd "$(dirname "$0")/.."
SWEEP_DIR=${SWEEP_DIR:?set SWEEP_DIR to the sweep directory (outside the checkout)}
PY=${PY:-.venv/bin/python}
# One loop per sweep directory: a second would remove the PAUSE meant for the first, and the two
# would train the sweep's jobs side by side. The lock goes with this process, however it ends.
command -v flock >/dev/null || { echo "error: flock (util-linux) is not installed" >&2; exit 2; }
mkdir -p "$SWEEP_DIR"
exec 9>>"$SWEEP_DIR/.resume.lock"
if ! flock -n 9; then
  echo "error: $SWEEP_DIR is already run by another experiments/resume.sh; stop that one first" >&2
  exit 2
fi
rm -f "$SWEEP_DIR/PAUSE"
# nice alone does not yield the cores where the kernel groups processes by session
# (sched_autogroup, on by default): a session started with setsid is a group of its own and
# gets an equal share. Its group's nice is what yields them to the rest of the machine.
if [ -w /proc/self/autogroup ]; then echo 19 > /proc/self/autogroup; fi
rc=0
while [ ! -e "$SWEEP_DIR/PAUSE" ]; do
  echo "$(date -u +%FT%TZ) sweep starts: $*"
  nice -n 19 "$PY" -m es_atari "$@" "hydra.sweep.dir=$SWEEP_DIR"
  rc=$?
  echo "$(date -u +%FT%TZ) sweep ended: rc $rc"
  if [ "$rc" -eq 0 ] || [ "$rc" -eq 1 ]; then break; fi
  sleep 30
done
exit "$rc"  # 0 done, 1 jobs failed, else the sweep's own status (130: stopped)
