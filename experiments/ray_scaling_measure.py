"""The measurements of experiments/ray_scaling.py: the ES update in this process, and the
`ray` backend's driver on a local Ray instance (map and the tell broadcast per generation, their
CPU time in the driver, the actors and Ray's daemons, the bytes per worker, actor start-up and
memory), and `ray.wait`'s cost per call in flight. The stand-in worker the actors run is the
script's (experiments/ray_scaling.py `StandIn`), passed in as `worker`."""

from __future__ import annotations

import copy
import functools
import logging
import os
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

DIM = 1_005_670  # A3C FF parameters for Pong's 6 actions (docs/scaling.md, "What travels")
NOISE_SIZE, NOISE_SEED = 250_000_000, 123  # the paper-size table (conf/es/openai.yaml)
SEED = 0
WAIT_COUNTS = (64, 256, 720, 1440, 2880)  # calls in flight: one per actor, up to 2 x 1,440
CPUS = 2.0  # logical CPUs declared to Ray: the machine's own; actors get a share each
ACTOR_MEMORY = 200 << 20  # ~ an actor's own memory (USS: ray, numpy, torch and cv2 loaded)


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
    from es_atari.atari.replica import AtariTask
    from es_atari.core.replica import EVAL_MEMBER

    indices = rng.integers(0, NOISE_SIZE - DIM + 1, size=population // 2, dtype=np.int64)
    noops = rng.integers(0, 31, size=population + evals)
    tasks = [
        AtariTask(generation, m, int(indices[m // 2]), int(noops[m]), 5000)
        for m in range(population)
    ]
    tasks += [AtariTask(generation, EVAL_MEMBER, 0, int(n), 5000) for n in noops[population:]]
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
    worker: Callable[[float], Any],
    actor_counts: list[int],
    populations: list[int],
    works_ms: list[float],
    paper_population: int,
    generations: int,
) -> tuple[list[dict[str, Any]], list[dict[str, Any]], list[dict[str, Any]]]:
    """Rows of (backend kind, actors, population, work) settings; the work settings above 0 ms
    and the paper's population run with the most actors only. And ray.wait's cost. The actors
    are `worker(work_s)` (the script's StandIn: run, tell and set_work)."""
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
        backend = make_backend("ray", functools.partial(worker, 0.0), actors, cpus_per_worker=share)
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
