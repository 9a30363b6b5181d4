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
    alone; a few ms: episodes that overlap it) and returns a real `Result`, and `tell` returns
    a real `TellInfo` without updating anything, so the messages and their bytes are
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
"""

from __future__ import annotations

import argparse
import copy
import functools
import hashlib
import json
import logging
import math
import os
import shutil
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from es_atari.core.threads import THREAD_ENV

ISOLATED_MARK = "ES_ATARI_RAY_SCALING_NS"  # set for the re-executed copy inside the namespace
WRAPPER = (
    *("unshare", "--net", "--pid", "--fork", "--kill-child", "--mount-proc"),
    *("sh", "-c", 'ip link set lo up && exec "$@"', "sh"),
)
DIM = 1_005_670  # A3C FF parameters for Pong's 6 actions (docs/scaling.md, "What travels")
NOISE_SIZE, NOISE_SEED = 250_000_000, 123  # the paper-size table (conf/es/openai.yaml)
SEED = 0
PAPER_FRAMES = 1_000_000_000  # the paper's Atari budget (§4.2; conf/budget/paper.yaml)
PAPER_EVAL = 50  # evaluation episodes per generation at the paper's population (1%)
WAIT_COUNTS = (64, 256, 720, 1440, 2880)  # calls in flight: one per actor, up to 2 x 1,440
CPUS = 2.0  # logical CPUs declared to Ray: the machine's own; actors get a share each
ACTOR_MEMORY = 200 << 20  # ~ an actor's own memory (USS: ray, numpy, torch and cv2 loaded)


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
        from es_atari.atari.replica import Result
        from es_atari.atari.rollout import Episode

        start = time.perf_counter()
        spin(self.work_s)
        # a typical early Pong episode (runs/bench/Pong.json: 3,441 frames, ~856 steps)
        episode = Episode(-21.0 + task.member % 3, 856, 3441, False)
        return Result(task, episode, time.perf_counter() - start)

    def tell(self, generation: int, indices: np.ndarray, returns: np.ndarray) -> Any:
        from es_atari.core.strategy import TellInfo

        digest = hashlib.sha256(np.ascontiguousarray(returns).tobytes()).hexdigest()
        return TellInfo(generation, digest, 30.4, 0.01, 47.0)  # sizes as a real update's


# --- the update, in this process -------------------------------------------------------------


def measure_update(populations: list[int], reps: int) -> list[dict[str, Any]]:
    """strategy.tell at each population on the paper's table, and its weighted noise sum
    alone; medians of `reps` after one untimed call (scipy's import, first touches)."""
    from es_atari.core import strategy
    from es_atari.core.noise import NoiseTable, ensure_table

    cache = os.environ.get("ES_ATARI_CACHE", "~/.cache/es_atari")
    ensure_table(cache, NOISE_SIZE, NOISE_SEED)  # builds it once (7 s) if this machine lacks it
    table = NoiseTable.open(cache, NOISE_SIZE, NOISE_SEED)
    # read it once: in training the page cache holds the table, so no update pays the disk
    for start in range(0, NOISE_SIZE, 1 << 24):
        float(table.get(start, min(1 << 24, NOISE_SIZE - start)).sum())
    rng = np.random.default_rng(SEED)
    rows = []
    for population in populations:
        # the reference code's hyperparameters (conf/es/openai.yaml); they do not change the cost
        params = strategy.ESParams(population, 0.02, 0.01, 0.9, 0.999, 1e-8, 0.005, "average", SEED)
        state = strategy.init_state(rng.standard_normal(DIM).astype(np.float32) * 0.05)
        returns = rng.normal(-20, 1, size=(params.pairs, 2)).round()
        total, gradient = [], []
        for rep in range(reps + 1):
            indices = strategy.ask(params, state.generation, table.size, DIM)
            start = time.perf_counter()
            strategy.estimate_gradient(returns, indices, table, DIM, params)
            summed = time.perf_counter()
            state, _ = strategy.tell(state, params, table, indices, returns)
            if rep:
                gradient.append(summed - start)
                total.append(time.perf_counter() - summed)
        rows.append(
            {
                "population": population,
                "tell_s": statistics.median(total),
                "gradient_s": statistics.median(gradient),
                "reps": reps,
            }
        )
    return rows


# --- the driver, on a local Ray instance ------------------------------------------------------


@dataclass
class CpuSample:
    actors: float
    daemons: float


def cpu_sample() -> CpuSample:
    """CPU seconds so far of the actors and of everything else in the PID namespace but this
    process (raylet, GCS, agents): inside it, every process there is Ray's or ours."""
    import psutil

    me = os.getpid()
    sample = CpuSample(0.0, 0.0)
    for p in psutil.process_iter(["cmdline", "cpu_times"]):
        times = p.info["cpu_times"]
        if times is None or p.pid == me:
            continue
        if " ".join(p.info["cmdline"] or []).startswith("ray::_Shell"):
            sample.actors += times.user + times.system
        else:
            sample.daemons += times.user + times.system
    return sample


def actor_memory() -> tuple[float, float]:
    """Mean RSS and USS of the actors' processes (MB)."""
    import psutil

    rss, uss = [], []
    for p in psutil.process_iter(["cmdline"]):
        if " ".join(p.info["cmdline"] or []).startswith("ray::_Shell"):
            mem = p.memory_full_info()
            rss.append(mem.rss / 2**20)
            uss.append(mem.uss / 2**20)
    return statistics.mean(rss), statistics.mean(uss)


def generation_tasks(
    generation: int, population: int, evals: int, rng: np.random.Generator
) -> tuple[list[Any], np.ndarray, np.ndarray]:
    """A generation's tasks and its tell arguments, as es_atari/atari/kind.py builds them."""
    from es_atari.atari.replica import EVAL_MEMBER, Task

    indices = rng.integers(0, NOISE_SIZE - DIM + 1, size=population // 2, dtype=np.int64)
    noops = rng.integers(0, 31, size=population + evals)
    tasks = [
        Task(generation, m, int(indices[m // 2]), int(noops[m]), 5000) for m in range(population)
    ]
    tasks += [Task(generation, EVAL_MEMBER, 0, int(n), 5000) for n in noops[population:]]
    returns = rng.normal(-20, 1, size=(population // 2, 2)).round()
    return tasks, indices, returns


KEYS = (
    *("map_s", "tell_s", "gen_s", "map_cpu_s", "tell_cpu_s", "map_main_s", "tell_main_s"),
    *("actor_cpu_s", "daemon_cpu_s", "bytes_per_worker"),
)


def measure_setting(
    backend: Any, population: int, generations: int, rng: np.random.Generator
) -> dict[str, Any]:
    """Medians over `generations` generations of map + tell, after one warm-up generation."""
    evals = max(1, population // 100)  # the paper budget's 1% (50 of 5,000)
    samples: dict[str, list[float]] = {k: [] for k in KEYS}
    for g in range(generations + 1):
        tasks, indices, returns = generation_tasks(g, population, evals, rng)
        backend.traffic_bytes()  # reset the counters
        before = cpu_sample()
        # wall clock; this process's CPU (every thread: Ray's core worker threads included);
        # its main thread's CPU (the Python side of map and broadcast)
        clocks = [(time.perf_counter(), time.process_time(), time.thread_time())]
        results = backend.map(tasks)
        clocks.append((time.perf_counter(), time.process_time(), time.thread_time()))
        infos = backend.broadcast("tell", g, indices, returns)
        clocks.append((time.perf_counter(), time.process_time(), time.thread_time()))
        (start, cpu0, main0), (mapped, cpu1, main1), (done, cpu2, main2) = clocks
        after = cpu_sample()
        sent = backend.traffic_bytes()
        assert len(results) == len(tasks) and len(infos) == backend.workers
        if g == 0:
            continue  # warm-up: first calls of each kind after a change
        for key, value in (
            ("map_s", mapped - start),
            ("tell_s", done - mapped),
            ("gen_s", done - start),
            ("map_cpu_s", cpu1 - cpu0),
            ("tell_cpu_s", cpu2 - cpu1),
            ("map_main_s", main1 - main0),
            ("tell_main_s", main2 - main1),
            ("actor_cpu_s", after.actors - before.actors),
            ("daemon_cpu_s", after.daemons - before.daemons),
            ("bytes_per_worker", statistics.mean(sent)),  # as progress.csv's column
        ):
            samples[key].append(value)
    out: dict[str, Any] = {k: statistics.median(v) for k, v in samples.items()}
    out["tasks"] = population + evals
    return out


def first_actors(backend: Any, n: int) -> Any:
    """The backend dealing its tasks and broadcasts to its first `n` actors only: its own map
    and broadcast, over a shorter list of slots. It spares starting a new set of actors for
    every count (about 3 s each here, most of it the torch and cv2 imports of
    pin_threads), which would not fit this benchmark's time on 2 cores; the driver waits only
    on the calls it has in flight, so idle actors cost it nothing but their share of the cores.
    A fresh backend of the smallest count is measured too, to compare."""
    view = copy.copy(backend)
    view._slots = backend._slots[:n]
    view.workers = n
    return view


def measure_wait(counts: tuple[int, ...], reps: int) -> list[dict[str, Any]]:
    """ray.wait(num_returns=1) on `n` pending calls and one finished one, as map calls it (over
    every call in flight, one per actor); the pending calls queue behind a sleeping actor."""
    import ray

    @ray.remote(num_cpus=0)
    class Gate:
        def hold(self, seconds: float) -> None:
            time.sleep(seconds)

        def after(self) -> None:
            return None

    gate = Gate.remote()
    gate.hold.remote(300.0)
    pending = [gate.after.remote() for _ in range(max(counts))]
    ready = ray.put(None)
    rows = []
    try:
        for n in counts:
            inflight = dict.fromkeys([*pending[:n], ready])  # map keeps a dict ref -> slot
            times = []
            for _ in range(reps):
                start = time.perf_counter()
                [found], _ = ray.wait(list(inflight), num_returns=1)
                times.append(time.perf_counter() - start)
                assert found == ready
            rows.append({"calls": n, "wait_s": statistics.median(times), "min_s": min(times)})
    finally:
        ray.kill(gate)
    return rows


def measure_driver(
    actor_counts: list[int],
    populations: list[int],
    works_ms: list[float],
    paper_population: int,
    generations: int,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]], list[dict[str, Any]]]:
    """Rows of (backend kind, actors, population, work) settings; the work settings above 0 ms
    and the paper's population run with the most actors only. And ray.wait's cost."""
    import psutil
    import ray

    from es_atari.core.backends import make_backend

    most = max(actor_counts)
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    ray.init(
        address="local",
        num_cpus=CPUS,
        include_dashboard=False,
        logging_level=logging.WARNING,
        log_to_driver=False,
        object_store_memory=200 << 20,  # nothing travels through it (scalars only)
    )
    share = CPUS / most  # 64 actors of 1/32 CPU each on 2 cores
    rng = np.random.default_rng(SEED)
    rows: list[dict[str, Any]] = []
    starts: list[dict[str, Any]] = []

    def start(actors: int) -> Any:
        free = psutil.virtual_memory().available
        if actors * ACTOR_MEMORY + (2 << 30) > free:
            raise SystemExit(f"error: {actors} actors need more than {free / 2**30:.1f} GiB")
        began = time.perf_counter()
        backend = make_backend(
            "ray", functools.partial(StandIn, 0.0), actors, cpus_per_worker=share
        )
        started = {"actors": actors, "start_s": time.perf_counter() - began}
        started["rss_mb"], started["uss_mb"] = actor_memory()
        starts.append(started)
        print(f"[ray] {actors} actors started in {started['start_s']:.1f} s", flush=True)
        return backend

    def measure(backend: Any, kind: str, pops: list[int], work: float) -> None:
        for population in pops:
            row = measure_setting(backend, population, generations, rng)
            row.update(kind=kind, actors=backend.workers, population=population, work_ms=work)
            rows.append(row)
            print(
                f"[ray] {kind}, {backend.workers:>3} actors, P {population:>5}, {work:g} ms: "
                f"{row['gen_s'] * 1e3:.0f} ms per generation",
                flush=True,
            )

    try:
        # first, while no actor shares the cores (64 of them take a while to go away)
        print("[ray] ray.wait on calls in flight ...", flush=True)
        waits = measure_wait(WAIT_COUNTS, reps=200)
        small = start(min(actor_counts))
        try:
            measure(small, "fresh", populations, 0.0)
        finally:
            small.close()
        backend = start(most)
        try:
            for actors in sorted(actor_counts):
                measure(first_actors(backend, actors), "view", populations, 0.0)
            if paper_population:
                measure(backend, "view", [paper_population], 0.0)
            for work in (w for w in works_ms if w > 0):
                backend.broadcast("set_work", work / 1e3)
                measure(backend, "view", populations, work)
        finally:
            backend.close()
    finally:
        ray.shutdown()
    return rows, starts, waits


# --- the projection ---------------------------------------------------------------------------


@dataclass(frozen=True)
class DriverModel:
    """The driver's seconds per generation on N CPUs (one actor each), from measured figures:
    per task what map cost at `actors` actors, plus ray.wait's growth from `actors` calls in
    flight to N; per actor what the tell broadcast cost."""

    per_task_s: float
    per_actor_s: float
    wait_per_call_s: float
    actors: int

    def seconds(self, tasks: int, cpus: int) -> float:
        per_task = self.per_task_s + self.wait_per_call_s * (cpus - self.actors)
        return per_task * tasks + self.per_actor_s * cpus


def driver_model(rows: list[dict[str, Any]], waits: list[dict[str, Any]], cpu: str) -> DriverModel:
    """From the 0 ms row with the most actors and the largest population (the paper's), on
    `cpu`: "cpu" (the driver process, every thread: a driver with one core) or "main" (its
    main thread alone: Ray's threads on other cores of the driver's machine)."""
    zero = [r for r in rows if r["work_ms"] == 0 and r["kind"] == "view"]
    best = max(zero, key=lambda r: (r["actors"], r["population"]))
    slope = np.polyfit([w["calls"] for w in waits], [w["wait_s"] for w in waits], 1)[0]
    return DriverModel(
        best[f"map_{cpu}_s"] / best["tasks"],
        best[f"tell_{cpu}_s"] / best["actors"],
        float(slope),
        best["actors"],
    )


def project(
    model: DriverModel, update_s: float, population: int, frames_ep: float, per_core: float
) -> list[dict[str, Any]]:
    """T_gen(N) = max(T_share(N), T_driver(N)) + T_update on N CPUs, one actor each, where
    T_share = ceil(tasks / N) episodes of frames_ep / per_core seconds (the busiest worker)."""
    tasks = population + PAPER_EVAL
    episode_s = frames_ep / per_core

    def row(cpus: int, label: str) -> dict[str, Any]:
        share = math.ceil(tasks / cpus) * episode_s
        drive = model.seconds(tasks, cpus)
        gen = max(share, drive) + update_s
        gens = PAPER_FRAMES / (population * frames_ep)
        return {
            "cpus": cpus,
            "label": label,
            "share_s": share,
            "driver_s": drive,
            "update_s": update_s,
            "gen_s": gen,
            "frames_per_s": population * frames_ep / gen,
            "ideal_frames_per_s": cpus * per_core,
            "generations": gens,
            "budget_min": gens * gen / 60,
        }

    # where the driver saturates: the first N whose driver time reaches the episodes' time
    saturation = next(
        (n for n in range(2, 100_000) if model.seconds(tasks, n) >= tasks * episode_s / n), None
    )
    out = [row(2, ""), row(720, "paper, Atari"), row(1440, "paper, Humanoid")]
    if saturation:
        out.append(row(saturation, "driver saturates"))
    return sorted(out, key=lambda r: r["cpus"])


# --- printing ---------------------------------------------------------------------------------


def print_tables(
    rows: list[dict[str, Any]],
    starts: list[dict[str, Any]],
    waits: list[dict[str, Any]],
    updates: list[dict[str, Any]],
    args: argparse.Namespace,
) -> dict[str, Any]:
    ms = 1e3
    print("\nMEASURED: the ray backend's driver, stand-in workers (medians per generation, ms)")
    print(
        " kind actors   pop tasks work | map_ms tell_ms gen_ms | driver cpu: map tell | "
        "main: map tell | us/task us/actor | actors_cpu ray_cpu | bytes/worker formula"
    )
    for r in rows:
        formula = 407 * r["tasks"] / r["actors"] + 12 * r["population"] + 441
        print(
            f"{r['kind']:>5} {r['actors']:>6} {r['population']:>5} {r['tasks']:>5} "
            f"{r['work_ms']:>4g} | {r['map_s'] * ms:>6.1f} {r['tell_s'] * ms:>7.1f} "
            f"{r['gen_s'] * ms:>6.1f} | {r['map_cpu_s'] * ms:>15.1f} {r['tell_cpu_s'] * ms:>4.1f} "
            f"| {r['map_main_s'] * ms:>9.1f} {r['tell_main_s'] * ms:>4.1f} "
            f"| {r['map_cpu_s'] / r['tasks'] * 1e6:>7.0f} "
            f"{r['tell_cpu_s'] / r['actors'] * 1e6:>8.0f} | {r['actor_cpu_s'] * ms:>10.0f} "
            f"{r['daemon_cpu_s'] * ms:>7.0f} | {r['bytes_per_worker']:>12,.0f} {formula:>7,.0f}"
        )
    print(f"\nMEASURED: actor start (make_backend, actors of {CPUS / max(args.actors):g} CPU)")
    for s in starts:
        print(
            f"{s['actors']:>6} actors: {s['start_s']:.1f} s, per actor RSS {s['rss_mb']:.0f} MB,"
            f" USS {s['uss_mb']:.0f} MB"
        )
    print("\nMEASURED: ray.wait(num_returns=1) over the calls in flight, in the driver")
    for w in waits:
        print(
            f"{w['calls']:>6} calls: {w['wait_s'] * 1e6:6.0f} us (fastest {w['min_s'] * 1e6:.0f})"
        )
    print(f"\nMEASURED: the ES update (strategy.tell), {DIM:,} parameters, 250M table, numpy")
    for u in updates:
        print(
            f"population {u['population']:>5}: tell {u['tell_s'] * ms:8.1f} ms, of which the "
            f"weighted noise sum {u['gradient_s'] * ms:8.1f} ms (median of {u['reps']})"
        )
    paper = max(updates, key=lambda u: u["population"])
    print(
        f"\nPROJECTED (the model of docs/scaling.md): population {paper['population']:,} + "
        f"{PAPER_EVAL} eval episodes, {args.frames_per_episode:,.0f} frames per episode, "
        f"{args.frames_per_core_s:,.0f} frames/s per CPU, the update {paper['tell_s']:.2f} s"
    )
    summary: dict[str, Any] = {}
    for cpu, what in (("cpu", "driver process, all threads"), ("main", "main thread only")):
        model = driver_model(rows, waits, cpu)
        print(
            f"\ndriver = {what}: {model.per_task_s * 1e6:.0f} us per task (map, "
            f"{model.actors} actors) + {model.wait_per_call_s * 1e9:.0f} ns per task per further "
            f"call in flight (ray.wait), {model.per_actor_s * 1e6:.0f} us per actor (tell)"
        )
        print(
            "  CPUs  share_s driver_s update_s  gen_s   frames/s  ideal frames/s  generations  "
            "1B frames (min)"
        )
        projected = project(
            model,
            paper["tell_s"],
            paper["population"],
            args.frames_per_episode,
            args.frames_per_core_s,
        )
        for p in projected:
            print(
                f"{p['cpus']:>6} {p['share_s']:>8.2f} {p['driver_s']:>8.2f} "
                f"{p['update_s']:>8.2f} {p['gen_s']:>6.2f} {p['frames_per_s']:>10,.0f} "
                f"{p['ideal_frames_per_s']:>15,.0f} {p['generations']:>12.1f} "
                f"{p['budget_min']:>16,.1f}  {p['label']}"
            )
        summary[cpu] = {"driver_model": model.__dict__, "projected": projected}
    return summary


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
        args.actors, args.populations, args.work_ms, args.paper_population, args.generations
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
