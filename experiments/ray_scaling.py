"""`python experiments/ray_scaling.py [--actors 2,4,8,16,32,64] [--populations 40,200,1000]
[--work-ms 0,2] [--paper-population 5000] [--generations 4] [--out FILE]`

What the driver of Algorithm 2 (Salimans et al. 2017, §2.1: the driver deals scalars out and
gathers scalars back, every worker applies the update itself) costs on the `ray` backend as the
number of actors grows, and what that implies toward the paper's scale (720 CPUs for an Atari
game in about an hour, §4.2; 1,440 for 3D Humanoid in about 10 minutes; both in the abstract).

Measured, on this machine:
  * the driver: a local Ray instance with many more actors than cores (64 actors of 1/32 CPU
    each on 2 cores), driven through the project's own backend (make_backend("ray", ...)) with
    a stand-in worker: `run(task)` spins for a fixed CPU time (0 ms: the driver's overhead
    alone; a few ms: episodes that overlap it) and returns a real `AtariResult`, and `tell`
    returns a real `TellInfo` without updating anything, so the messages and their bytes are
    training's. Per generation: the wall time of `map` and of the `tell` broadcast, the CPU
    time of the driver's process in each (Ray's threads in it included) and of its main
    thread, of the actors and of Ray's daemons, and the bytes per worker the backend counts;
  * `ray.wait` on N pending calls and one finished one, as the backend's map waits on every
    call in flight (one per actor) for each task: its cost per call in flight;
  * the update: es_atari/core/strategy.py's `tell` for the A3C FF network (Pong: 1,005,670 float32
    parameters) on the paper-size noise table (250M values), at population 40 and at the
    paper's 5,000, in this process with numpy.
Projected (the last table): per-generation wall time, throughput and the 1-billion-frame budget
at 2, 720 and 1,440 CPUs and where the driver saturates, from those figures, the per-core
frames/s measured for Pong (`--frames-per-core-s`, docs/experiments.md) and the frames per
episode of runs/bench/Pong.json (`--frames-per-episode`); the model is in docs/scaling.md.

Ray runs inside network and PID namespaces of its own with only `lo` up, as tests/test_ray.py
does: as root, the script re-executes itself under `unshare` (elsewhere run it under the same
wrapper), so Ray binds 127.0.0.1 only and every process of it ends with the script.

This module: the stand-in worker, the namespace and the command line; the measurements are in
experiments/ray_scaling_measure.py, the projection and the printed tables in
experiments/ray_scaling_model.py.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shutil
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

if not __package__:  # run as a script (as the re-executed copy is): the repository root first
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from es_atari.core.threads import THREAD_ENV
from experiments.ray_scaling_measure import measure_driver, measure_update
from experiments.ray_scaling_model import print_tables

ISOLATED_MARK = "ES_ATARI_RAY_SCALING_NS"  # set for the re-executed copy inside the namespace
WRAPPER = (
    *("unshare", "--net", "--pid", "--fork", "--kill-child", "--mount-proc"),
    *("sh", "-c", 'ip link set lo up && exec "$@"', "sh"),
)


# --- the stand-in worker (built in each actor) ---------------------------------------------


def spin(seconds: float) -> None:
    """Burn `seconds` of this thread's CPU time: an episode's cost, independent of how many
    actors share the core (a wall-clock sleep would cost the cores nothing)."""
    end = time.thread_time() + seconds
    while time.thread_time() < end:
        pass


class StandIn:
    """A replica without the game: its answers have the shapes (and pickled sizes) of
    es_atari/atari/replica.py's, its cost per task is `work_s` of CPU."""

    def __init__(self, work_s: float = 0.0) -> None:
        self.work_s = work_s

    def set_work(self, work_s: float) -> float:
        self.work_s = work_s
        return work_s

    def run(self, task: Any) -> Any:
        from es_atari.atari.replica import AtariResult
        from es_atari.core.generation import Episode

        start = time.perf_counter()
        spin(self.work_s)
        # a typical early Pong episode (runs/bench/Pong.json: 3,441 frames, ~856 steps)
        episode = Episode(-21.0 + task.member % 3, 856, 3441, False)
        return AtariResult(task, episode, time.perf_counter() - start)

    def tell(self, generation: int, indices: np.ndarray, returns: np.ndarray) -> Any:
        from es_atari.core.strategy import TellInfo

        digest = hashlib.sha256(np.ascontiguousarray(returns).tobytes()).hexdigest()
        return TellInfo(digest, 30.4, 0.01, 47.0)  # sizes as a real update's


# --- the namespace ----------------------------------------------------------------------------


def isolated() -> bool:
    """Only `lo` in this network namespace (/proc/net is the calling process's namespace)."""
    lines = Path("/proc/net/dev").read_text().splitlines()[2:]
    return {line.split(":")[0].strip() for line in lines} == {"lo"}


def reexec_isolated() -> None:
    if os.geteuid() != 0 or not (shutil.which("unshare") and shutil.which("ip")):
        raise SystemExit(
            "error: Ray must run in a network namespace with only lo up; as root this script "
            f"enters one itself; otherwise run: {' '.join(WRAPPER)} {sys.executable} "
            f"{' '.join(sys.argv)}"
        )
    # one BLAS/OpenMP thread, as in a replica, set before numpy loads in the new process
    env = {**os.environ, ISOLATED_MARK: "1", **dict.fromkeys(THREAD_ENV, "1")}
    script = str(Path(__file__).resolve())
    os.execvpe(WRAPPER[0], [*WRAPPER, sys.executable, script, *sys.argv[1:]], env)


def ints(text: str) -> list[int]:
    return [int(x) for x in text.split(",") if x]


def floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[1])
    parser.add_argument("--actors", type=ints, default=[2, 4, 8, 16, 32, 64])
    parser.add_argument("--populations", type=ints, default=[40, 200, 1000])
    parser.add_argument("--work-ms", type=floats, default=[0.0, 2.0])
    parser.add_argument("--paper-population", type=int, default=5000)
    parser.add_argument("--generations", type=int, default=4, help="measured, after 1 warm-up")
    parser.add_argument("--update-reps", type=int, default=3)
    # docs/experiments.md: the `local` Pong runs' 16,100-16,200 frames/s on 2 idle cores
    parser.add_argument("--frames-per-core-s", type=float, default=8100.0)
    # runs/bench/Pong.json: frames per training episode, Pong, 5,000-step cap
    parser.add_argument("--frames-per-episode", type=float, default=3441.0)
    parser.add_argument("--out", type=Path, default=None, help="also write the figures as JSON")
    args = parser.parse_args(argv)
    if 0.0 not in args.work_ms or args.paper_population < 2 or args.generations < 1:
        parser.error("--work-ms must include 0, --paper-population >= 2, --generations >= 1")
    if not isolated():
        if os.environ.get(ISOLATED_MARK):
            raise SystemExit("error: the namespace has interfaces other than lo")
        reexec_isolated()
    began = time.perf_counter()
    print(f"[update] populations 40 and {args.paper_population:,} ...", flush=True)
    updates = measure_update([40, args.paper_population], args.update_reps)
    rows, starts, waits = measure_driver(
        StandIn,
        args.actors,
        args.populations,
        args.work_ms,
        args.paper_population,
        args.generations,
    )
    summary = print_tables(rows, starts, waits, updates, args)
    print(
        f"\n{time.strftime('%Y-%m-%d %H:%M')}, {os.cpu_count()} cores, "
        f"{time.perf_counter() - began:.0f} s in all"
    )
    if args.out:
        report = {"rows": rows, "starts": starts, "waits": waits, "updates": updates, **summary}
        args.out.write_text(json.dumps(report, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
