"""The model of experiments/scaling_model.py against measured generations on this machine: 2 to 64
actors on 1 to 4 Ray nodes (ray.cluster_utils.Cluster, all on this machine's cores), driven
through the project's own backend (make_backend("ray", ...)) with a stand-in worker
(experiments/scaling_standin.py): `run(task)` spins for the CPU time its task names (drawn,
seeded, from a gamma distribution of episode times) and `tell` applies a small real update
(es_atari/core/strategy.py). The model is given the same episode times, the calibrated costs,
and the machine's real cores (shared by the driver, every actor and Ray's daemons), and predicts
each generation's wall time."""

from __future__ import annotations

import itertools
import logging
import os
import statistics
import time
from typing import Any

import numpy as np

from experiments.scaling_calibrate import measure_cores
from experiments.scaling_cluster import simulate
from experiments.scaling_model import Costs, Layout, Update
from experiments.scaling_standin import POPULATION, SpinWorker, draw_generation

SETTINGS = ((1, (2, 8)), (2, (16,)), (4, (32, 64)))  # nodes, the actor counts measured on them
QUICK = ((1, (2,)), (2, (8,)))
# a pool per node (backend.replicas_per_actor = k): nodes, the k measured on them
POOLED = ((2, (4,)), (4, (4, 8)))
POOLED_QUICK = ((2, (2,)),)
POOL_DESIGN = "after, pool per node"  # the model's static dealer per machine


def measure_generations(backend: Any, generations: int, seed: int) -> list[dict[str, Any]]:
    """map + tell of `generations` generations after one warm-up: wall times and the draws."""
    rng = np.random.default_rng(seed)
    out = []
    for g in range(generations + 1):
        tasks, indices, returns = draw_generation(g, rng)
        start = time.perf_counter()
        results = backend.map(tasks)
        infos = backend.broadcast("tell", g, indices, returns)
        wall = time.perf_counter() - start
        assert len(results) == len(tasks) and infos  # an answer per actor (per node pool)
        if g:
            out.append({"wall_s": wall, "works": [t.work_s for t in tasks]})
    return out


def backend_design() -> str:
    """`after` if the backend in this tree deals chunks (its actors' run_chunk), else `before`."""
    from es_atari.core.backends import ray as backend

    shell = getattr(backend, "Shell", None) or getattr(backend, "_Shell", None)
    return "after" if hasattr(shell, "run_chunk") else "before"


def predict(
    works: list[float],
    actors: int,
    alive: int,
    costs: Costs,
    update: Update,
    cores: float,
    pools: int = 0,
) -> float:
    """The model on this machine: one machine of `cores` real cores (less what the `alive`
    actors' idle threads take) shared by the driver, the actors and Ray's daemons; every
    replica applies the stand-in's whole update (it does not split it). `pools` > 0: that many
    node pools of actors / pools replicas, modelled as the pool per machine (the machine's
    cores divided among them; the pool's pipes at their measured costs)."""
    shared = Costs(**{**costs.__dict__, "idle_actor_cores": 0.0})
    left = max(0.1, cores - costs.idle_actor_cores * alive)
    if pools:
        layout = Layout(actors, pools, left / pools, driver_shares=True)
        update = Update(update.full_s * actors / pools, 0.0, 0.0)
        return simulate("after", layout, shared, update, works, dealers=True)[
            "seconds_per_generation"
        ]
    layout = Layout(actors, 1, left, driver_shares=True)
    design = backend_design()
    if design == "after":  # parts of full_s / actors each: each the whole small update
        update = Update(update.full_s * actors, 0.0, 0.0)
    return simulate(design, layout, shared, update, works)["seconds_per_generation"]


def validate(
    costs: Costs, update: Update, niceness: int, quick: bool, generations: int
) -> list[dict[str, Any]]:
    """Every setting: a fresh cluster of `nodes` nodes, one backend, the measured views."""
    import ray
    from ray.cluster_utils import Cluster

    from es_atari.core.backends import make_backend

    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    rows = []
    settings = [(nodes, n, 1) for nodes, counts in (QUICK if quick else SETTINGS) for n in counts]
    pooled = POOLED_QUICK if quick else POOLED
    settings += [(nodes, nodes * k, k) for nodes, ks in pooled for k in ks]
    for nodes, group in itertools.groupby(settings, key=lambda x: x[0]):
        cluster = Cluster(
            initialize_head=True,
            head_node_args={"num_cpus": 1, "include_dashboard": False},
        )
        try:
            for _ in range(nodes - 1):
                cluster.add_node(num_cpus=1)
            cluster.wait_for_nodes()
            ray.init(address=cluster.address, logging_level=logging.WARNING, log_to_driver=False)
            for _, n, k in group:
                began = time.perf_counter()
                backend = make_backend(
                    "ray",
                    SpinWorker,
                    n // k,
                    address="auto",
                    cpus_per_worker=nodes / n,
                    replicas_per_actor=k,
                )
                start_s = time.perf_counter() - began
                probe = measure_cores(niceness, processes=n, seconds=1.0)
                cores = min(float(os.cpu_count() or 2), probe["cores"])
                try:
                    gens = measure_generations(backend, generations, seed=n)
                finally:
                    backend.close()
                load = os.getloadavg()[0]
                walls = [g["wall_s"] for g in gens]
                pools = nodes if k > 1 else 0
                preds = [predict(g["works"], n, n, costs, update, cores, pools) for g in gens]
                row = {
                    "actors": n // k,
                    "replicas_per_actor": k,
                    "nodes": nodes,
                    "measured_s": statistics.median(walls),
                    "predicted_s": statistics.median(preds),
                    "measured_each_s": walls,
                    "predicted_each_s": preds,
                    "tasks": POPULATION + 2,
                    "design": POOL_DESIGN if k > 1 else backend_design(),
                    "episode_cpu_s": statistics.median(sum(g["works"]) for g in gens),
                    "actor_start_s": start_s / n,
                    "load_average_1min": load,
                    "cores": cores,
                    "cores_probe": probe,
                }
                row["error"] = row["predicted_s"] / row["measured_s"] - 1.0
                rows.append(row)
                print(
                    f"[validate] {n // k:>2} actors of {k} on {nodes} node(s): measured "
                    f"{row['measured_s']:.2f} s, predicted {row['predicted_s']:.2f} s "
                    f"({row['error']:+.0%}), load {load:.1f}",
                    flush=True,
                )
        finally:
            ray.shutdown()
            cluster.shutdown()
    return rows
