"""`python -m experiments.scaling_network --json runs/bench/scaling.json [--nodes 1,2,...]`

The overhead of the real cluster path, measured on an emulated network, beside the model's
prediction (experiments/scaling_model.py, experiments/scaling_dealers.py): 1 to 32 Ray nodes,
each a machine of its own network, PID and mount namespaces (its own /tmp/ray and /dev/shm),
joined by one switch that holds every frame for 0.1, 0.5 or 2 ms one way.

The machines and the switch: experiments/scaling_netns.py. The switch is
experiments/netem/delay_switch.c, a learning Ethernet switch in user space over one TAP device
per namespace, built here with the system's C compiler: it stands in for
`tc qdisc add ... netem delay`, which this machine's kernel lacks (no sch_netem, no modules).

Each setting trains the classic kind's CartPole through the real loop (`python -m es_atari
kind=classic ... backend=ray`, a node pool per node): its map, split, tell and checkpoint, with
episodes cut at one step so that what a generation costs is the driver's, the network's and the
nodes' cost per node. A row's measured overhead is the median of progress.csv's generation_s
over the generations after the first, less the workers' CPU time (cpu_s) spread over the CPUs;
the predicted overhead is the model's generation for the same layout, costs and tasks, less the
same, with the cores the idle cluster takes of the box (measured before each run: its raylets,
agents and GCS on the same 2 cores) taken from every node's. One row throttles one node's
processes to a fifth of a core (cgroup v1 `cpu.cfs_quota_us`, cgroup v2's `cpu.max`).

As root only (namespaces, TAP devices, cgroups); every namespace, the switch and every process
of Ray end in `finally`. Only loopback and the namespaces' own 10.78.0.0/24 are used.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import pandas as pd

from experiments.scaling_cluster import chunk_divisor, model_costs
from experiments.scaling_dealers import DealerGeneration
from experiments.scaling_files import file_costs
from experiments.scaling_model import Layout, Rounds, Update
from experiments.scaling_netns import (
    NODE_CPUS,
    Machine,
    busy_cores,
    cluster,
    environment,
    ip,
    round_trip_s,
    start_node,
    throttle,
)

DELAYS_MS = (0.1, 0.5, 2.0)
NODES = (1, 2, 4, 8, 16, 32)
THROTTLE_QUOTA = 0.2  # the throttled node's share of a core
RUN_S = 600.0  # one measured training run: the deadline
# The measured run: CartPole through the real loop, a node pool per node, one-step episodes
TRAIN = (
    "kind=classic",
    "game=CartPole",
    "budget=classic_smoke",
    "backend=ray",
    f"backend.replicas_per_actor={NODE_CPUS}",
    "es.episode_cap.mode=fixed",
    "es.episode_cap.initial=1",
    "evaluate.at_end=false",
)


def predict(row: dict[str, Any], cal: dict[str, Any], probe: dict[str, float]) -> dict[str, Any]:
    """The model's generation for a measured row: its layout (a pool of NODE_CPUS replicas
    per node, the driver on the head), its tasks at the row's measured CPU time each, one-way
    latency the switch's own plus the delay between nodes, the loop's rounds (the split, the
    tell, a checkpoint every generation), the driver's files; less the same episodes' time."""
    nodes, cpus = row["nodes"], row["nodes"] * NODE_CPUS
    latency = probe["base_one_way_s"] + row["delay_ms"] / 1e3 if nodes > 1 else 0.0
    costs = model_costs(cal, "validation", 0.0, latency)
    apart = row["throttle_quota"] if row["throttled"] else 0.0
    background = row.get("background_cores", 0.0)  # measured since 2026-12-25
    layout = Layout(
        cpus, nodes, probe["cores"], True, one_box=True, last_apart=apart, background=background
    )
    episodes = [row["cpu_s"] / row["tasks"]] * row["tasks"]
    divisor = chunk_divisor()
    # the path the row measured: node pools take the split and the tell in one round since
    # 2026-12-25 (its split_s 0); rows measured before played them as two
    fused = row.get("split_s") == 0
    rounds = Rounds(split=not fused, checkpoint_every=1, save_s=probe["save_s"])
    model = DealerGeneration(
        *(layout, costs, Update(), episodes),
        **dict(chunks=divisor, floor=1.0, divisor=divisor, pipes=True, feed=0.0),
        rounds=rounds,
        local_first=True,
    )
    out = model.run()
    generation = out["seconds_per_generation"] + probe["driver_files_s"]
    marks = model.marks
    split_end = marks["map"] if fused else marks["split"]
    return {
        "predicted_generation_s": generation,
        "predicted_overhead_s": generation - row["cpu_s"] / cpus,
        "predicted_play_s": marks["map"],
        "predicted_split_s": split_end - marks["map"],
        "predicted_tell_s": marks["tell_end"] - split_end,
        "predicted_checkpoint_s": marks["tell"] - marks["tell_end"],
    }


def measure_run(
    head: Machine, env: dict[str, str], run_dir: Path, nodes: int, generations: int
) -> dict[str, Any]:
    """One training run on the cluster: its generations' times from progress.csv."""
    population = 8 * NODE_CPUS * nodes  # 8 one-step tasks per replica
    overrides = [
        *TRAIN,
        f"backend.address={ip(0)}:6379",
        f"budget.generations={generations + 1}",
        f"es.population={population}",
        f"hydra.run.dir={run_dir}",
    ]
    began = time.perf_counter()
    head.run(f"python -m es_atari {' '.join(overrides)}", env, RUN_S)
    wall = time.perf_counter() - began
    log = pd.read_csv(run_dir / "progress.csv")
    rows = log.iloc[1:]  # the first: actors warming up
    run_name = run_dir.name
    cpus = NODE_CPUS * nodes
    # a generation whole: the step of wall_s between rows takes in the checkpoint and the
    # files written after each row, which generation_s does not
    cycle = log["wall_s"].diff().iloc[1:]
    overhead = cycle - rows["cpu_s"] / cpus
    return {
        "run": run_name,
        "population": population,
        "tasks": population + int(rows["eval_episodes"].median()),
        "generations": len(rows),
        "generation_s": statistics.median(cycle),
        "cpu_s": statistics.median(rows["cpu_s"]),
        **{c: statistics.median(rows[c]) for c in ("play_s", "split_s", "tell_s")},
        "measured_overhead_s": float(overhead.median()),
        "measured_overhead_each_s": [float(x) for x in overhead],
        "run_wall_s": wall,
    }


def measure(
    counts: list[int], delays: list[float], generations: int, work: Path
) -> tuple[list[dict[str, Any]], dict[str, float]]:
    """Every setting's row, growing one cluster from 1 node to the most, the delays at each
    size, then the throttled row; and the probe: the switch's own latency, the file costs."""
    env = environment(work)
    rows: list[dict[str, Any]] = []
    probe: dict[str, float] = {}
    with cluster(max(counts), work) as (machines, switch):
        if len(machines) > 1:
            probe["base_one_way_s"] = round_trip_s(machines[0], machines[1], env) / 2

        def one(nodes: int, delay: float, throttled: bool, name: str) -> None:
            switch.delay(delay)
            row: dict[str, Any] = {"nodes": nodes, "delay_ms": delay, "throttled": int(throttled)}
            if nodes > 1:
                row["round_trip_ms"] = round_trip_s(machines[0], machines[1], env) * 1e3
            if throttled:
                row["throttle_quota"] = THROTTLE_QUOTA
            row["background_cores"] = busy_cores()  # the idle cluster, before its run
            row |= measure_run(machines[0], env, work / name, nodes, generations)
            rows.append(row)
            print(
                f"[network] {nodes:>2} node(s), {delay} ms{', one throttled' if throttled else ''}"
                f": generation {row['generation_s'] * 1e3:.1f} ms, overhead "
                f"{row['measured_overhead_s'] * 1e3:.1f} ms",
                flush=True,
            )

        started = 0
        for nodes in counts:
            for m in machines[started:nodes]:
                start_node(m, env)
            started = nodes
            for delay in delays if nodes > 1 else [0.0]:
                one(nodes, delay, False, f"run-{nodes}-{delay}")
        nodes = max(counts)
        if nodes > 1:  # the last node on a fifth of a core
            throttle(machines[nodes - 1], THROTTLE_QUOTA)
            one(nodes, DELAYS_MS[1], True, "run-throttled")
        params = json.loads((work / rows[0]["run"] / "run.json").read_text())["n_params"]
        probe |= file_costs(work, int(params))
        probe["cores"] = float(os.cpu_count() or 1)  # every machine's processes share them
    return rows, probe


def repredict(rows: list[dict[str, Any]], cal: dict[str, Any], probe: dict[str, float]) -> None:
    """Each measured row's prediction and error, from the model as it is now. The model's
    per-call costs are the stand-in's (experiments/scaling_calibrate.py); what the real path
    costs a node beyond them (its pool's replicas, the classic kind's tasks, the driver's own
    Python per node) is read off the 1-node row, the calibration row, as seconds per node and
    generation, and added per node to every other row's prediction (on one box, every node's
    CPU adds up). `predicted_model_only_s`: the model without it."""
    probe.setdefault("cores", float(os.cpu_count() or 1))  # a probe from before it was kept
    for row in rows:
        row |= predict(row, cal, probe)
        row["predicted_model_only_s"] = row["predicted_overhead_s"]
    calibration = [r for r in rows if r["nodes"] == 1 and not r["throttled"]]
    per_node = 0.0
    if calibration:
        one = calibration[0]
        per_node = one["measured_overhead_s"] - one["predicted_model_only_s"]
        one["calibration"] = True
    probe["real_path_per_node_s"] = per_node
    for row in rows:
        row["predicted_overhead_s"] = row["predicted_model_only_s"] + per_node * row["nodes"]
        row["error"] = row["predicted_overhead_s"] / row["measured_overhead_s"] - 1.0
        row["error_model_only"] = row["predicted_model_only_s"] / row["measured_overhead_s"] - 1.0


def overhead_validation(
    cal: dict[str, Any], counts: list[int], delays: list[float], generations: int
) -> tuple[list[dict[str, Any]], dict[str, float]]:
    """The rows, measured and predicted (with `cal`, the model's calibration), and the probe."""
    with tempfile.TemporaryDirectory(prefix="es-atari-network-") as tmp:
        rows, probe = measure(counts, delays, generations, Path(tmp))
    repredict(rows, cal, probe)
    for row in rows:
        print(
            f"[network] {row['nodes']:>2} node(s), {row['delay_ms']} ms"
            f"{', one throttled' if row['throttled'] else ''}: overhead measured "
            f"{row['measured_overhead_s'] * 1e3:.1f} ms, predicted "
            f"{row['predicted_overhead_s'] * 1e3:.1f} ms ({row['error']:+.0%})",
            flush=True,
        )
    return rows, probe


def number_list(text: str, kind: type, least: float) -> list:
    try:
        out = [kind(x) for x in text.split(",")]
    except ValueError:
        out = []
    if not out or min(out) < least:
        raise argparse.ArgumentTypeError(
            f"{text!r} is invalid; valid: comma-separated numbers >= {least}"
        )
    return out


def main(argv: list[str] | None = None) -> int:
    from experiments.scaling import Parser  # one-line errors

    parser = Parser(prog="python -m experiments.scaling_network")
    parser.add_argument("--json", type=Path, required=True, help="the scaling JSON to add to")
    parser.add_argument("--nodes", type=lambda t: number_list(t, int, 1), default=list(NODES))
    parser.add_argument(
        "--delays", type=lambda t: number_list(t, float, 0.0), default=list(DELAYS_MS)
    )
    parser.add_argument("--generations", type=int, default=6, help="measured per setting")
    args = parser.parse_args(argv)
    if args.generations < 1:
        parser.error(f"--generations={args.generations} is invalid; valid: an integer >= 1")
    if os.geteuid() != 0:
        raise SystemExit("error: namespaces, TAP devices and cgroups need root")
    result = json.loads(args.json.read_text()) if args.json.is_file() else {}
    if "calibration" not in result:
        raise SystemExit(
            f"error: {args.json} has no calibration; valid: a JSON that "
            "`python -m experiments.scaling --json PATH` wrote"
        )
    rows, probe = overhead_validation(
        result["calibration"], sorted(args.nodes), args.delays, args.generations
    )
    result["overhead_validation"] = rows
    result["overhead_validation_probe"] = probe
    args.json.write_text(json.dumps(result, indent=1, default=float) + "\n")
    print(f"[done] {len(rows)} rows -> {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
