"""The costs experiments/scaling_model.py is fed, measured on this machine, each with how it was
measured and the load average when it was (a shared 2-core machine: medians of repeats).

  * the update: es_atari/core/strategy.py `tell` at each workload's population and parameter
    count, on the paper-size noise table (250M values, in the page cache), in 1 process and in
    2 processes at once (the memory bandwidth they share: `contention`);
  * Ray, on a local instance with `ACTORS` actors of the project's backend (make_backend("ray",
    ...)) and the stand-in worker of scaling_standin.py: the driver's CPU per task of its map
    (every thread of the driver's process), of a submit alone, per chunk of k tasks, the
    broadcast by value and by reference (one ray.put), ray.wait per call in flight, the actors'
    and Ray's daemons' CPU per call, an idle actor's CPU, and an actor's start;
  * a node pool's pipes, the cores this process's children get here now (the validation's
    machine), and a replica's checkpoint (experiments/scaling_files.py).
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import os
import pickle
import statistics
import time
from typing import Any

import numpy as np

from experiments.scaling_files import measure_checkpoints
from experiments.scaling_standin import POPULATION, SpinTask, SpinWorker, small_update_s
from experiments.scaling_workloads import ATARI_DIM, HUMANOID_DIM, tell_message

NOISE_SIZE, NOISE_SEED = 250_000_000, 123  # the paper-size table (conf/es/openai.yaml)
ACTORS = 8
WAIT_COUNTS = (16, 256, 1024, 2880)


def load() -> float:
    return round(os.getloadavg()[0], 2)


def _dumps(obj: object) -> bytes:
    return pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)


# --- the update ---------------------------------------------------------------------------------


def _tell_times(population: int, dim: int, reps: int, barrier: Any, out: Any) -> None:
    """In a process: `reps` tells (after one untimed), each started with the others at once."""
    from es_atari.core import strategy
    from es_atari.core.noise import NoiseTable

    cache = os.environ.get("ES_ATARI_CACHE", "~/.cache/es_atari")
    table = NoiseTable.open(cache, NOISE_SIZE, NOISE_SEED)
    rng = np.random.default_rng(0)
    params = strategy.ESParams(population, 0.02, 0.01, 0.9, 0.999, 1e-8, 0.005, "average", 0)
    state = strategy.init_state(rng.standard_normal(dim).astype(np.float32) * 0.05)
    returns = rng.normal(0, 1, size=(params.pairs, 2))
    total, adam = [], []
    for rep in range(reps + 1):
        indices = strategy.ask(params, rep, table.size, dim)
        barrier.wait()
        start = time.thread_time()  # CPU time: stalls on memory count, a busy core does not
        grad = strategy.estimate_gradient(returns, indices, table, dim, params)
        summed = time.thread_time()
        step, _ = strategy.adam_step(state.adam, -grad + np.float32(0.005) * state.theta, params)
        strategy.sha256_of(state.theta + step)
        if rep:
            total.append(summed - start)
            adam.append(time.thread_time() - summed)
    out.put((statistics.median(total), statistics.median(adam)))


def measure_update(population: int, dim: int, reps: int) -> dict[str, Any]:
    """The update alone and two at once: each process's median gradient time, its Adam step."""
    from es_atari.core.noise import NoiseTable, ensure_table

    cache = os.environ.get("ES_ATARI_CACHE", "~/.cache/es_atari")
    ensure_table(cache, NOISE_SIZE, NOISE_SEED)
    table = NoiseTable.open(cache, NOISE_SIZE, NOISE_SEED)
    for start in range(0, NOISE_SIZE, 1 << 24):  # in the page cache, as in training
        float(table.get(start, min(1 << 24, NOISE_SIZE - start))[::1024].sum())
    row: dict[str, Any] = {"population": population, "dim": dim, "reps": reps}
    ctx = mp.get_context("fork")
    for k in (1, 2):
        barrier, out = ctx.Barrier(k), ctx.Queue()
        procs = [
            ctx.Process(target=_tell_times, args=(population, dim, reps, barrier, out))
            for _ in range(k)
        ]
        for p in procs:
            p.start()
        got = [out.get(timeout=600) for _ in procs]
        for p in procs:
            p.join()
        row[f"gradient_{k}_s"] = statistics.mean(g[0] for g in got)
        row[f"adam_{k}_s"] = statistics.mean(g[1] for g in got)
        row[f"load_{k}"] = load()
    row["contention"] = max(0.0, row["gradient_2_s"] / row["gradient_1_s"] - 1.0)
    row["how"] = (
        "strategy.estimate_gradient (the update's weighted noise sum, its cost) and adam_step: "
        f"thread CPU time (memory stalls count, time waiting for a core does not), median of "
        f"{reps} after 1 untimed, in 1 process and in 2 processes started together (a barrier "
        "before each rep); contention = t2 / t1 - 1"
    )
    return row


# --- the cores here -------------------------------------------------------------------------------


def _spin_at(niceness: int, seconds: float, out: Any) -> None:
    os.nice(niceness)
    start, cpu = time.perf_counter(), time.process_time()
    while time.perf_counter() - start < seconds:
        pass
    out.put((time.process_time() - cpu) / (time.perf_counter() - start))


def measure_cores(niceness: int, processes: int = 2, seconds: float = 2.0) -> dict[str, Any]:
    """The CPU `processes` busy processes at `niceness` get per second of wall time, together:
    the cores as many actors get here now, beside whatever else runs."""
    ctx = mp.get_context("fork")
    out = ctx.Queue()
    procs = [ctx.Process(target=_spin_at, args=(niceness, seconds, out)) for _ in range(processes)]
    for p in procs:
        p.start()
    cores = sum(out.get(timeout=60) for _ in procs)
    for p in procs:
        p.join()
    return {
        "cores": cores,
        "niceness": niceness,
        "load": load(),
        "how": f"{processes} processes spinning {seconds:g} s at niceness {niceness}: their "
        "CPU / wall, summed",
    }


# --- Ray --------------------------------------------------------------------------------------


def cpu_of_others() -> tuple[float, float]:
    """CPU seconds so far of the actors and of Ray's daemons (everything else in the PID
    namespace but this process)."""
    import psutil

    me, actors, daemons = os.getpid(), 0.0, 0.0
    for p in psutil.process_iter(["cmdline", "cpu_times"]):
        t = p.info["cpu_times"]
        if t is None or p.pid == me:
            continue
        if " ".join(p.info["cmdline"] or []).startswith("ray::Shell"):
            actors += t.user + t.system
        else:
            daemons += t.user + t.system
    return actors, daemons


def actor_niceness() -> int:
    import psutil

    for p in psutil.process_iter(["cmdline"]):
        if " ".join(p.info["cmdline"] or []).startswith("ray::Shell"):
            return int(p.nice())
    return 0


def _clock() -> tuple[float, float, float]:
    return time.perf_counter(), time.process_time(), time.thread_time()


def measure_wait(counts: tuple[int, ...], reps: int) -> dict[str, Any]:
    """ray.wait(num_returns=1) over n pending calls and one finished one: the slope."""
    import ray

    @ray.remote(num_cpus=0)
    class Gate:
        def hold(self, seconds: float) -> None:
            time.sleep(seconds)

        def after(self) -> None:
            return None

    gate = Gate.remote()
    gate.hold.remote(120.0)
    pending = [gate.after.remote() for _ in range(max(counts))]
    ready = ray.put(None)
    rows = []
    for n in counts:
        calls = [*pending[:n], ready]
        times = []
        for _ in range(reps):
            start = time.perf_counter()
            ray.wait(list(calls), num_returns=1)
            times.append(time.perf_counter() - start)
        rows.append({"calls": n, "wait_s": statistics.median(times)})
    ray.kill(gate)
    slope = float(np.polyfit([r["calls"] for r in rows], [r["wait_s"] for r in rows], 1)[0])
    return {"rows": rows, "per_call_s": max(0.0, slope), "load": load()}


def _deal(backend: Any, tasks: list[Any], k: int, in_flight: int) -> dict[str, float]:
    """A map by hand on the backend's actors (as the `before` backend deals with k=1 and one
    in flight, the `after` one with chunks): per call, the driver's CPU (process, main thread)
    and the actors' and Ray daemons' CPU."""
    import ray

    handles = [s.handle for s in backend._slots]
    chunks = [tasks[i : i + k] for i in range(0, len(tasks), k)]
    n, inflight = len(chunks), {}
    a0, d0 = cpu_of_others()
    t0 = _clock()

    def deal(a: int) -> None:
        if chunks:
            inflight[handles[a].call.remote(_dumps(("run_chunk", chunks.pop())))] = a

    for a in list(range(len(handles))) * in_flight:
        deal(a)
    while inflight:
        [ref], _ = ray.wait(list(inflight), num_returns=1)
        pickle.loads(ray.get(ref))
        deal(inflight.pop(ref))
    t1 = _clock()
    a1, d1 = cpu_of_others()
    return {
        "driver_s": (t1[1] - t0[1]) / n,
        "driver_main_s": (t1[2] - t0[2]) / n,
        "actor_s": (a1 - a0) / n,
        "daemon_s": (d1 - d0) / n,
    }


def _submits(backend: Any, tasks: list[Any]) -> float:
    """A submit alone (pickle, .remote), main thread CPU; then all are awaited."""
    import ray

    handles = [s.handle for s in backend._slots]
    start = time.thread_time()
    refs = [
        handles[i % len(handles)].call.remote(_dumps(("run_chunk", [t])))
        for i, t in enumerate(tasks)
    ]
    per = (time.thread_time() - start) / len(tasks)
    ray.get(refs)
    return per


def _broadcasts(backend: Any, message: tuple, reps: int) -> dict[str, float]:
    """The tell to every actor by value (one call per actor carrying it, blocking gets in
    order: the `before` broadcast) and by reference (one ray.put, one call per actor with
    the reference): the driver's CPU per actor, and the put's."""
    import ray

    handles = [s.handle for s in backend._slots]
    value, ref_, put = [], [], []
    data = _dumps(message)
    for _ in range(reps):
        c0 = time.process_time()
        for r in [h.call.remote(data) for h in handles]:
            ray.get(r)
        c1 = time.process_time()
        obj = ray.put(data)
        c2 = time.process_time()
        for r in [h.call.remote(obj) for h in handles]:
            ray.get(r)
        c3 = time.process_time()
        value.append((c1 - c0) / len(handles))
        put.append(c2 - c1)
        ref_.append((c3 - c2) / len(handles))
    return {
        "by_value_per_actor_s": statistics.median(value),
        "put_s": statistics.median(put),
        "by_ref_per_actor_s": statistics.median(ref_),
        "bytes": len(data),
    }


def measure_ray(messages: dict[str, tuple], reps: int = 5) -> dict[str, Any]:
    """Every Ray figure, on a local instance (2 CPUs declared) with ACTORS stand-in actors."""
    import ray

    from es_atari.core.backends import make_backend

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    ray.init(
        address="local",
        num_cpus=2,
        include_dashboard=False,
        logging_level=logging.WARNING,
        log_to_driver=False,
        object_store_memory=1 << 28,
    )
    out: dict[str, Any] = {"actors": ACTORS}
    try:
        out["wait"] = measure_wait(WAIT_COUNTS, reps=100)
        began = time.perf_counter()
        backend = make_backend("ray", SpinWorker, ACTORS, cpus_per_worker=2 / ACTORS)
        out["actor_start_s"] = (time.perf_counter() - began) / ACTORS
        out["actor_niceness"] = actor_niceness()
        tasks = [SpinTask(0, m, 0, 0.0) for m in range(1000)]
        try:
            _deal(backend, tasks[:100], 1, 1)  # warm-up
            for name, k, flight in (("single", 1, 1), ("chunk16", 16, 2)):
                got = [(_deal(backend, tasks, k, flight), load()) for _ in range(reps)]
                out[name] = {
                    key: statistics.median(g[0][key] for g in got) for key in got[0][0]
                } | {"load": [g[1] for g in got], "tasks_per_call": k, "in_flight": flight}
            out["how"] = (
                f"maps of {len(tasks)} zero-work tasks by hand on {ACTORS} actors of the "
                "project's backend (Shell.call of the stand-in's run_chunk), one task per "
                f"call and one in flight per actor, then 16 per call and 2 in flight; median "
                f"of {reps}: the driver's process CPU (every thread) and main thread CPU per "
                "call; the actors' and Ray daemons' CPU (psutil) per call"
            )
            out["chunk_task_s"] = max(
                0.0, (out["chunk16"]["driver_s"] - out["single"]["driver_s"]) / 15
            )
            out["submit_main_s"] = statistics.median(_submits(backend, tasks) for _ in range(3))
            out["broadcast"] = {k: _broadcasts(backend, m, reps) for k, m in messages.items()}
            a0, _ = cpu_of_others()
            time.sleep(3.0)
            a1, _ = cpu_of_others()
            out["idle_actor_cores"] = (a1 - a0) / 3.0 / ACTORS
        finally:
            backend.close()
    finally:
        ray.shutdown()
    out["load"] = load()
    return out


def measure_pipes(tasks: int = 2000, reps: int = 3) -> dict[str, float]:
    """A node pool's costs (es_atari/core/backends/pool.py): zero-work maps on 2 workers, dealt
    a task at a time; the dealer's CPU per task (half each way) and the replicas' (psutil)."""
    import psutil

    from es_atari.core.backends.pool import PoolBackend

    pool, dealer, workers = PoolBackend(SpinWorker, 2), [], []
    try:
        # the replicas: the forkserver's children (its own process is this one's child)
        kids = [c for c in psutil.Process().children(recursive=True) if c.ppid() != os.getpid()]
        batch = [SpinTask(0, i, 0, 0.0) for i in range(tasks)]
        pool.map(batch[:100])  # warm
        for _ in range(reps):
            cpu0, kid0 = time.process_time(), sum(sum(k.cpu_times()[:2]) for k in kids)
            pool.map(batch)
            dealer.append((time.process_time() - cpu0) / tasks)
            workers.append((sum(sum(k.cpu_times()[:2]) for k in kids) - kid0) / tasks)
    finally:
        pool.close()
    half = statistics.median(dealer) / 2
    return {"pipe_send_s": half, "pipe_recv_s": half, "pipe_worker_s": statistics.median(workers)}


def calibrate(quick: bool, latency_s: float, fetch_bps: float, cores: int) -> dict[str, Any]:
    """Every measurement, and the assumptions the model adds to them."""
    import experiments.scaling_calibrate as cal

    reps = 1 if quick else 3
    out: dict[str, Any] = {"started": time.strftime("%Y-%m-%d %H:%M:%S"), "load": cal.load()}
    print("[calibrate] the update, 1 and 2 processes at once ...", flush=True)
    out["update"] = {
        "atari_paper": cal.measure_update(5000, ATARI_DIM, reps),
        "humanoid": cal.measure_update(10_000, HUMANOID_DIM, reps),
    }
    out["small_update_s"] = small_update_s()
    print("[calibrate] Ray: calls, chunks, waits, broadcasts ...", flush=True)
    messages = {
        "atari_paper": tell_message(5000, ATARI_DIM),
        "humanoid": tell_message(10_000, HUMANOID_DIM),
        "validation": tell_message(POPULATION, 1000),
    }
    out["ray"] = cal.measure_ray(messages, reps=3 if quick else 5)
    out["ray"]["replay_s"] = {
        k: u["gradient_1_s"] + u["adam_1_s"] for k, u in out["update"].items()
    }
    out["ray"]["replay_how"] = "a replacement replays one update a generation since the checkpoint"
    print("[calibrate] a node pool's pipes ...", flush=True)
    out["pipes"] = cal.measure_pipes(reps=reps)
    print("[calibrate] a replica's checkpoint ...", flush=True)
    out["checkpoint_s"] = measure_checkpoints()
    out["assumed"] = {
        "latency_s": latency_s,
        "fetch_bytes_per_s": fetch_bps,
        "cores_per_machine": cores,
        "broadcast_split": "by value: half of the per-actor CPU to send, half to take the answer",
        "driver": "the driver (or each dealer's driver link) on a core of its own, not counted "
        "in cpus; its CPU figures are the whole process's (Ray's threads in it)",
    }
    for k, u in out["update"].items():
        print(
            f"[calibrate] update {k}: {u['gradient_1_s']:.3f} s alone, "
            f"{u['gradient_2_s']:.3f} s two at once",
            flush=True,
        )
    return out
