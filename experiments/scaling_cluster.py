"""The cluster model (experiments/scaling_model.py, experiments/scaling_dealers.py) run at a
cluster's sizes: one generation's row (`simulate`), the rows of a workload per CPU count and
design (`rows_for`), and the model's costs and update from a calibration
(experiments/scaling_calibrate.py) with the assumptions it adds."""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from typing import Any

import numpy as np

from experiments.scaling_dealers import DealerGeneration
from experiments.scaling_model import Costs, Generation, Layout, Update, lpt_makespan

CPUS = (18, 72, 144, 720, 1440, 10000)
CORES_PER_MACHINE = 18  # 1,440 CPUs = 80 machines, as the paper's Humanoid run (abstract)
LATENCY_S = 100e-6  # one message one way on a cluster's LAN: assumed (loopback only here)
FETCH_BYTES_PER_S = 1e9  # a machine fetching the put tell from the object store: assumed
DEALERS = "after_dealers"  # the dynamic dealer per machine (experiments/scaling_dealers.py)
ONE_PER_ACTOR = "after_one_replica_per_actor"  # backend.replicas_per_actor: 1, one driver


def simulate(design: str, *workload: Any, dealers: bool = False, **tree: Any) -> dict[str, Any]:
    """One generation's row: its times, efficiency and the ideal schedule's efficiency.
    `workload`: scaling_model.Generation's layout, costs, update and episodes (seconds each).
    `after_dealers`: dealers dealing ranges on demand (`tree`: DealerGeneration's group, feed);
    `dealers` with `after`: a dealer per machine with a static equal share (the backend's
    pools until 2026-12-25)."""
    if design == DEALERS:
        model: Generation = DealerGeneration(*workload, chunks=chunk_divisor(), **tree)
    else:
        model = Generation(*workload, design, dealers, chunk_divisor())
    out: dict[str, Any] = model.run()
    total, cpus = float(np.sum(model.episodes)), model.layout.actors
    ideal = lpt_makespan(model.episodes, cpus)
    gen = out["seconds_per_generation"]
    out.update(
        cpus=cpus,
        design=design,
        episodes_s=ideal,
        driver_s=max(0.0, out["map_s"] - ideal),  # the map beyond the ideal schedule
        broadcast_s=max(0.0, out["tell_s"] - out["update_s"]),
        efficiency=total / (cpus * gen) if gen else 1.0,
        ideal_efficiency=total / (cpus * ideal) if ideal else 1.0,
    )
    out["overhead_frac"] = (out["driver_s"] + out["broadcast_s"] + out["update_s"]) / gen
    return {k: float(v) if isinstance(v, np.floating) else v for k, v in out.items()}


def chunk_divisor() -> int:
    """The backend's: a chunk is remaining // (CHUNKS x actors) tasks (2 where it has none)."""
    from es_atari.core.backends import ray as backend

    return int(getattr(backend, "CHUNKS", 2))


def layout_for(cpus: int) -> Layout:
    return Layout(cpus, math.ceil(cpus / CORES_PER_MACHINE), float(CORES_PER_MACHINE))


def rows_for(
    work: dict[str, Any], costs: Costs, update: Update, cpus: Sequence[int], dealers: bool = False
) -> list[dict[str, Any]]:
    """Means over the workload's sampled generations, per CPU count and design: `after` is
    a pool per node dealt an equal share (`dealers`: the static dealer per machine; the
    backend's until 2026-12-25), beside it the backend with one replica per actor, and the
    dynamic dealers (DEALERS), nearest the backend's pools fed on demand."""
    rows = []
    designs = {"after": "after"} if dealers else {"before": "before", "after": ONE_PER_ACTOR}
    for n in cpus:
        for design, label in (designs if dealers else designs | {DEALERS: DEALERS}).items():
            gens = [
                simulate(design, layout_for(n), costs, update, e, dealers=dealers)
                for e in work["episodes"]
            ]
            row = {k: statistics.mean(g[k] for g in gens) for k in gens[0] if k != "design"}
            zero = simulate(
                design, layout_for(n), Costs(), Update(), work["episodes"][0], dealers=dealers
            )
            row["zero_overhead_efficiency"] = zero["efficiency"]  # every cost 0: dealing alone
            row.update(cpus=n, design=label, machines=layout_for(n).machines)
            if dealers:
                row["dealers"] = row["machines"]
            rows.append(row)
    return rows


def model_costs(cal: dict[str, Any], message: str, bytes_: float, latency: float) -> Costs:
    ray = cal["ray"]
    one, b = ray["single"], ray["broadcast"][message]
    wait = ray["wait"]["per_call_s"]
    submit = one["driver_s"] * min(1.0, ray["submit_main_s"] / max(1e-9, one["driver_main_s"]))
    half = b["by_value_per_actor_s"] / 2  # assumed: half to send, half to take the answer
    return Costs(
        submit_s=submit,
        get_s=max(0.0, one["driver_s"] - submit - wait * ray["actors"]),
        wait_per_call_s=wait,
        chunk_task_s=ray["chunk_task_s"],
        actor_call_s=one["actor_s"],
        daemon_call_s=one["daemon_s"],
        bcast_submit_s=half,
        bcast_get_s=half,
        put_s=b["put_s"],
        ref_submit_s=max(0.0, b["by_ref_per_actor_s"] - half),
        fetch_s=latency + bytes_ / FETCH_BYTES_PER_S if latency else 0.0,
        latency_s=latency,
        idle_actor_cores=ray["idle_actor_cores"],
        **cal.get("pipes", {}),  # a node pool's pipes (none in a calibration from before them)
    )


def model_update(u: dict[str, Any]) -> Update:
    return Update(u["gradient_1_s"] + u["adam_1_s"], u["adam_1_s"], u["contention"])
