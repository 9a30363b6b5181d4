"""backend=ray with a pool per actor (`backend.replicas_per_actor` > 1: each Ray actor a
process pool of replicas on its node, fed a generation's tasks range after range as its replicas
free;
es_atari/core/backends/ray_actor.py), on a real loopback cluster of two 2-CPU nodes.

As in tests/test_ray.py, each test's cluster runs in a subprocess of its own,
`python -m tests.test_ray_pools <scenario>`, inside new network and PID namespaces where only
`lo` is up, so that the kernel ends every process of the cluster with it; the scenario also
shuts it down in a `finally`.
"""

from __future__ import annotations

import json
import os
import pickle
import signal
import sys
import threading
import time
from pathlib import Path

import pandas as pd
import pytest

from . import test_ray
from .conftest import make_config
from .test_ray import GENERATIONS, SMOKE, in_namespace, loopback_cluster, needs_cluster, shas

serial = test_ray.serial  # the fixture: serial's run of the same config, to compare with

POOLED = ("backend=ray", "backend.replicas_per_actor=2")


def in_cluster(scenario: str, run_dir: Path, timeout: float = 420) -> str:
    out = in_namespace("tests.test_ray_pools", scenario, str(run_dir), timeout=timeout)
    return out.stdout + out.stderr


@needs_cluster
@pytest.mark.slow
def test_a_pool_per_actor_gives_serials_theta_fed_range_after_range(tmp_path, serial):
    d = tmp_path / "run"
    in_cluster("train", d)
    report = json.loads((tmp_path / "report.json").read_text())
    assert shas(d) == shas(serial)
    df = pd.read_csv(d / "progress.csv")
    assert (df["workers"] == 4).all() and (df["worker_failures"] == 0).all()
    # two actors, one per node, each with a pool of 2 replicas (their processes below it)
    assert len(report["actors"]) == 2 and all(n == 2 for n in report["replicas"]), report
    # fed on demand, range after range of at least a task per replica, each task once
    for tasks, fed, calls in report["maps"]:
        assert fed == tasks and [n for n in calls if n].count(1) <= 1, report["maps"]
        assert len([n for n in calls if n]) > len(report["actors"]), report["maps"]
        assert calls.count(0) == len(report["actors"]), calls  # each pool's last call answers
    # the split and the tell in one call to each node pool a generation, not two
    sent = report["sent"]
    assert sent["split_then_broadcast"] == GENERATIONS * len(report["actors"]), sent
    assert "share_gradient" not in sent and "tell" not in sent, sent
    assert (df["split_s"] == 0).all() and (df["tell_s"] > 0).all()


@needs_cluster
@pytest.mark.slow
def test_a_replica_stopped_in_a_node_pool_costs_one_failure_and_the_deadline(tmp_path, serial):
    d = tmp_path / "run"
    out = in_cluster("stop", d)
    report = json.loads((tmp_path / "report.json").read_text())
    assert shas(d) == shas(serial)
    df = pd.read_csv(d / "progress.csv")
    assert df["worker_failures"].sum() == 1, df["worker_failures"].tolist()
    assert f"(pid {report['stopped']}) was silent" in out and "killed as hung" in out


# --- what runs inside the namespace ---------------------------------------------------------


def _pools() -> dict[int, list[int]]:
    """Each actor's pid -> the pids of its pool's replicas (children of its fork server)."""
    import psutil

    pools = {}
    for p in psutil.process_iter(["cmdline"]):
        if " ".join(p.info["cmdline"] or []).startswith("ray::Shell"):
            below = [c for c in p.children(recursive=True) if c.ppid() != p.pid]
            pools[p.pid] = sorted(c.pid for c in below)
    return pools


def _after_generation(run_dir: Path, n: int) -> None:
    progress, deadline = run_dir / "progress.csv", time.time() + 240
    while time.time() < deadline:
        if progress.exists() and len(progress.read_text().splitlines()) - 1 >= n:
            return
        time.sleep(0.05)


def _look(run_dir: Path, report: dict) -> None:
    _after_generation(run_dir, 1)
    pools = _pools()
    report["actors"], report["replicas"] = sorted(pools), [len(v) for v in pools.values()]


def _stop_a_replica(run_dir: Path, report: dict) -> None:
    _after_generation(run_dir, 2)
    time.sleep(0.3)  # generation 2 is under way
    victim = max(pid for pids in _pools().values() for pid in pids)
    report["stopped"] = victim
    os.kill(victim, signal.SIGSTOP)


def main(name: str, run_dir: str) -> None:
    import collections

    import ray

    from es_atari.core.backends import ray as backend
    from es_atari.core.loop import train

    with loopback_cluster(run_dir, head_cpus=2, nodes=1, node_cpus=2) as (cluster, report):
        maps: list[tuple[int, list[int]]] = []  # per map: its tasks, the tasks of each call
        send, deal = backend.RayBackend._send, backend.RayBackend.map

        sent: list[str] = []  # the method each call names (a broadcast's is in the store)

        def counted(self, slot, method, args, size, **kw):
            if method == "run_chunk":
                maps[-1][1].append(len(pickle.loads(args[0])))
            elif method == "call":
                message = args[0] if isinstance(args[0], bytes) else ray.get(args[0])
                sent.append(pickle.loads(message)[0])
            return send(self, slot, method, args, size, **kw)

        def mapped(self, tasks):
            maps.append((len(tasks), []))
            return deal(self, tasks)

        backend.RayBackend._send, backend.RayBackend.map = counted, mapped
        stop = ("backend.deadline_s=20",)
        watch, extra = (_look, ()) if name == "train" else (_stop_a_replica, stop)
        threading.Thread(target=watch, args=(Path(run_dir), report), daemon=True).start()
        overrides = (*POOLED, f"backend.address={cluster.address}", *extra)
        train(make_config(*SMOKE, *overrides, f"budget.generations={GENERATIONS}"), Path(run_dir))
        report["maps"] = [(tasks, sum(calls), calls) for tasks, calls in maps]
        report["sent"] = dict(collections.Counter(sent))


if __name__ == "__main__":
    main(*sys.argv[1:])
