"""experiments/scaling_network.py: the delay switch that stands in for netem, and how a measured
row gets its prediction (the Ray runs themselves are the experiment's, not a test's)."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

from experiments import scaling_netns, scaling_network

ROOT = Path(__file__).resolve().parents[1]
needs_namespaces = pytest.mark.skipif(
    os.geteuid() != 0 or not (shutil.which("unshare") and shutil.which("ip")),
    reason="namespaces and TAP devices need root, unshare and ip",
)


@needs_namespaces
@pytest.mark.skipif(not (shutil.which("cc") or shutil.which("gcc")), reason="no C compiler")
def test_the_switch_holds_every_frame_for_its_delay(tmp_path):
    """Two machines on the switch: a TCP round trip is two frames' delays more than without."""
    env = scaling_netns.environment(tmp_path)
    with scaling_netns.cluster(2, tmp_path) as (machines, switch):
        quick = scaling_netns.round_trip_s(machines[0], machines[1], env)
        switch.delay(5.0)
        held = scaling_netns.round_trip_s(machines[0], machines[1], env)
    assert quick < 0.004
    assert 0.010 <= held < 0.010 + 0.004 + quick  # 2 x 5 ms, and little besides
    leftover = [m.proc.poll() is None for m in machines] + [switch.proc.poll() is None]
    assert not any(leftover)  # every namespace and the switch ended with the block


def test_each_row_is_predicted_with_the_real_paths_cost_per_node_from_the_one_node_row():
    cal = json.loads((ROOT / "runs/bench/scaling.json").read_text())["calibration"]
    probe = {"base_one_way_s": 30e-6, "save_s": 0.002, "driver_files_s": 0.005, "cores": 2.0}

    def row(nodes: int, delay: float, measured: float) -> dict:
        return {
            "nodes": nodes,
            "delay_ms": delay,
            "throttled": 0,
            "tasks": 16 * nodes + 1,
            "cpu_s": 0.004 * nodes,
            "measured_overhead_s": measured,
        }

    rows = [row(1, 0.0, 0.040), row(4, 0.5, 0.150), row(4, 2.0, 0.190)]
    scaling_network.repredict(rows, cal, probe)
    one, near, far = rows
    per_node = one["measured_overhead_s"] - one["predicted_model_only_s"]
    assert one["calibration"] and one["error"] == pytest.approx(0.0)
    assert probe["real_path_per_node_s"] == pytest.approx(per_node)
    for r in (near, far):
        assert r["predicted_overhead_s"] == pytest.approx(
            r["predicted_model_only_s"] + 4 * per_node
        )
        assert r["error"] == pytest.approx(r["predicted_overhead_s"] / r["measured_overhead_s"] - 1)
    # the delay: more latency on every message between nodes, more time predicted
    assert far["predicted_model_only_s"] > near["predicted_model_only_s"] + 0.005
    assert near["predicted_split_s"] > 0 and near["predicted_checkpoint_s"] > 0


PARTITIONED = (  # CartPole on 3 machines' node pools, long enough to cut one off mid-run
    "kind=classic",
    "game=CartPole",
    "budget=classic_smoke",
    "seed=0",
    "budget.generations=10",
    "es.population=48",
    "evaluate.at_end=false",
)


@needs_namespaces
@pytest.mark.slow
@pytest.mark.cluster  # a Ray cluster of 3 nodes: dealt with the others (tests/conftest.py)
@pytest.mark.skipif(not (shutil.which("cc") or shutil.which("gcc")), reason="no C compiler")
def test_a_node_partitioned_mid_run_costs_its_work_not_the_run(tmp_path):
    """3 Ray nodes on the switch; after 2 generations every frame to and from the third is
    dropped (as iptables DROP: no RST, no reply). Its pool's call is found silent at its
    deadline, its work dealt to the others and its replacement, with no CPU to start on,
    dropped: the run ends, with serial's parameters."""
    import time

    import pandas as pd

    from es_atari.core.loop import train

    from .conftest import make_config, shas

    serial = train(make_config(*PARTITIONED, "backend=serial"), tmp_path / "serial")
    env = scaling_netns.environment(tmp_path)
    run = tmp_path / "run"
    overrides = [
        *PARTITIONED,
        "backend=ray",
        f"backend.address={scaling_netns.ip(0)}:6379",
        f"backend.replicas_per_actor={scaling_netns.NODE_CPUS}",
        "backend.deadline_min_s=3",
        f"hydra.run.dir={run}",
    ]
    with scaling_netns.cluster(3, tmp_path) as (machines, switch):
        for m in machines:
            scaling_netns.start_node(m, env)
        proc = machines[0].start(
            f"python -m es_atari {' '.join(overrides)}", env, tmp_path / "train.out"
        )
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            progress = run / "progress.csv"
            if progress.exists() and len(progress.read_text().splitlines()) > 2:
                break
            time.sleep(0.05)
        switch.cut(2)
        cut_at = time.monotonic()
        proc.wait(timeout=300)
        took = time.monotonic() - cut_at
    out = (tmp_path / "train.out").read_text()
    assert proc.returncode == 0, out[-3000:]
    assert shas(run) == shas(serial)
    log = pd.read_csv(run / "progress.csv")
    assert log["worker_failures"].sum() >= 1, out[-3000:]
    # the run goes on without waiting for Ray's own 60 s heartbeat timeout: the call found
    # silent at its deadline (3 s), the replacement that cannot start dropped at its start's,
    # the checkpoint taken by a started node (docs/scaling.md, "Workers that die")
    slowest = log["generation_s"].max()
    print(f"after the cut: {took:.1f} s to the end, the slowest generation {slowest:.1f} s")
    assert took < 240 and slowest < 45, (took, log["generation_s"].tolist())
