"""backend=ray's split, its dealing of tasks in ranges, an actor Ray cannot reach for a moment,
and a node lost mid-run, on real loopback Ray clusters (ray.cluster_utils.Cluster).

As in tests/test_ray.py, each test's cluster runs in a subprocess of its own,
`python -m tests.test_ray_nodes <scenario>`, inside new network and PID namespaces where only
`lo` is up, so that the kernel ends every process of the cluster with it; the scenario also
shuts it down in a `finally`. The stand-in workers are in tests/test_ray_workers.py.
"""

from __future__ import annotations

import functools
import json
import subprocess
import sys
import threading
import time
from pathlib import Path

import pandas as pd
import pytest

from .conftest import made_once, make_config
from .test_ray import SMOKE, in_namespace, loopback_cluster, needs_cluster, shas

GENERATIONS = 18  # long enough for a node to go and another to come, mid-run


def in_cluster(scenario: str, run_dir: Path, timeout: float = 300) -> str:
    out = in_namespace("tests.test_ray_nodes", scenario, str(run_dir), timeout=timeout)
    return out.stdout + out.stderr


@needs_cluster
@pytest.mark.slow
def test_split_groups_actors_by_node_and_map_deals_ranges(tmp_path):
    log = in_cluster("calls", tmp_path / "run")
    report = json.loads((tmp_path / "report.json").read_text())
    # split: 2 actors on the head, 1 on the other node; each node's numbered 0..k-1, named by
    # the node's id, in slot order, and run where it says
    nodes = report["slot_nodes"]
    assert len(nodes) == 3 and sorted(nodes.count(n) for n in set(nodes)) == [1, 2]
    for i, (tag, part, parts, machine, here, _pid) in enumerate(report["split"]):
        assert (tag, machine, here) == ("g0", nodes[i], nodes[i])
        assert parts == nodes.count(nodes[i]) and part == nodes[:i].count(nodes[i])
    # map: serial's results in task order, in fewer calls than tasks, shrinking to single tasks
    assert report["map_same"] and report["failures_after_map"] == 0
    sizes = report["chunks"]
    assert sum(sizes) == 60 and len(sizes) < 60 and sizes[0] == 5 and sizes[-1] == 1
    # an actor unavailable once: a range is sent again (no failure); a broadcast is not sent
    # twice (its actor is taken for dead and replaced, replaying)
    assert report["unavailable_map_same"] and report["failures_after_unavailable_map"] == 0
    # (an actor still starting answers later, checked then: not waited for by a broadcast)
    assert set(report["broadcast"]) == {6} and len(report["broadcast"]) >= 2, report
    assert report["failures_after_broadcast"] == 1
    assert "unavailable, taken for dead" in log and "replaying 1 broadcast(s)" in log
    # an actor that dies mid-map: its replacement takes 8 s to start, and the others deal on
    # meanwhile (they play all 200 tasks before it is up); it then catches up on the broadcasts
    assert report["slow_map_same"] and report["failures_after_slow"] == 1
    assert report["results_while_starting"] > 0 and report["slow_map_s"] < 6.0
    # a broadcast does not wait for the replacement still building: the others answer, and it
    # takes the broadcast after its replay, checked once it is up (then all three agree)
    assert set(report["after_slow"]) == {6} and len(report["after_slow"]) >= 2, report
    assert report["after_started"] == [6, 6, 6], report
    assert report["slowest_task_s"] < 2.0, report["slowest_task_s"]


@pytest.fixture(scope="module")
def serial(tmp_path_factory) -> Path:
    """Serial's run of the smoke config, once for all of the session's workers."""
    from es_atari.core.loop import train

    def run(d: Path) -> None:
        train(make_config(*SMOKE, "backend=serial", f"budget.generations={GENERATIONS}"), d / "run")

    return made_once(tmp_path_factory, "ray-nodes-serial", run) / "run"


@needs_cluster
@pytest.mark.slow
@pytest.mark.parametrize("scenario, per_actor", [("node", 1), ("node_pools", 2)])
def test_a_node_lost_mid_run_costs_one_failure_and_its_actors_come_back(
    tmp_path, serial, scenario, per_actor
):
    """With one replica per actor, and with a pool of 2 replicas per actor (2-CPU nodes)."""
    d = tmp_path / "run"
    log = in_cluster(scenario, d, timeout=480)
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["removed"] and report["added"] is True, report
    assert shas(d) == shas(serial), log[-3000:]
    df = pd.read_csv(d / "progress.csv")
    assert df["worker_failures"].sum() == 1, df["worker_failures"].tolist()
    workers = (df["workers"] // per_actor).tolist()  # actors: replicas / replicas per actor
    assert workers[0] == 3 and 2 in workers and workers[-1] == 3, workers
    (line,) = [x for x in log.splitlines() if " lost with its " in x]
    assert line.startswith("node 127.0.0.1 lost with its 1 actor(s)")
    assert "going on with 2 actor(s) on 2 node(s); replicas placed again when CPUs" in line
    assert len([x for x in log.splitlines() if "joined, replaying" in x]) == 1


@needs_cluster
@pytest.mark.slow
def test_a_hung_tell_costs_a_few_median_tells_and_an_unplaced_replacement_is_dropped(tmp_path):
    """Deadlines from the phase's own answers: an actor that hangs in a broadcast is killed
    after a few of that broadcast's median answers (not a task's, not 600 s), its replacement's
    build and replay are not timed, and a replacement that finds no free CPU is dropped within
    its start deadline; the broadcasts meanwhile are answered by the actors left, not held."""
    log = in_cluster("deadlines", tmp_path / "run")
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["hung_answers"] == [0, 0] and report["hung_failures"] == 1, report
    assert report["hung_s"] < 30, report  # 2 s of silence, then a replacement built and caught up
    assert "was silent for 2 s" in log and "killed as hung" in log
    assert report["slowest_timed_s"] < 1.0, report  # no build or replay among the timed answers
    assert report["unplaced_started"] is False, report
    assert report["unplaced_answers"] == [0] and report["unplaced_s"] < 5, report  # not held
    assert report["dropped_s"] < 60, report
    assert "did not start in" in log and "dropped, its work dealt to the 1 actor(s) left" in log
    assert report["workers_after"] == 1


# --- what runs inside the namespace ---------------------------------------------------------


def _calls(address: str, run_dir: Path, report: dict) -> None:
    """split, map and unavailability on a 3-actor backend of Parts (2 on the head)."""
    import ray
    from ray.exceptions import ActorUnavailableError

    from es_atari.core.backends import make_backend
    from es_atari.core.backends.ray import RayBackend

    from .test_ray_workers import Parts

    sent: list[tuple[str, int]] = []  # (method, tasks) of every call sent
    once: set[str] = set()  # methods whose next call's answer first reads as unavailable
    unreachable: set = set()
    send, get = RayBackend._send, ray.get

    def counted(self, slot, method, args, size, **kw):
        send(self, slot, method, args, size, **kw)
        sent.append((method, kw.get("hi", 1) - kw.get("lo", 0)))
        if method in once:
            once.discard(method)
            unreachable.add(slot.queue[-1].ref)

    def flaky(ref, *args, **kwargs):
        if not isinstance(ref, list) and ref in unreachable:
            unreachable.discard(ref)
            raise ActorUnavailableError("injected by the test", None)
        return get(ref, *args, **kwargs)

    RayBackend._send, ray.get = counted, flaky  # type: ignore[method-assign]
    slow = Path(run_dir) / "slow-start"
    slow.parent.mkdir(parents=True, exist_ok=True)
    factory = functools.partial(Parts, 0, str(slow))
    backend = make_backend("ray", factory, None, max_failures=2, address=address)
    try:
        report["slot_nodes"] = [slot.node for slot in backend._slots]
        report["split"] = backend.split("part", "g0")
        tasks = list(range(60))
        sent.clear()
        report["map_same"] = backend.map(tasks) == [Parts().run(t) for t in tasks]
        report["chunks"] = [n for method, n in sent if method == "run_chunk"]
        report["failures_after_map"] = backend.failures()
        backend.broadcast("add", 1)
        once.add("run_chunk")
        report["unavailable_map_same"] = backend.map(tasks) == [Parts(1).run(t) for t in tasks]
        report["failures_after_unavailable_map"] = backend.failures()
        once.add("call")
        report["broadcast"] = backend.broadcast("add", 5)
        report["failures_after_broadcast"] = backend.failures()
        _slow_replacement(backend, slow, report)
    finally:
        backend.close()
        RayBackend._send, ray.get = send, get  # type: ignore[method-assign]


def _slow_replacement(backend, slow: Path, report: dict) -> None:
    """An actor dies mid-map and its replacement is slow to start: when did results come?"""
    from es_atari.core.backends.ray import RayBackend

    from .test_ray_workers import Parts

    slow.touch()  # from now on a new actor takes 8 s to build
    lost: list[float] = []
    results: list[tuple[float, int]] = []
    lose, result = RayBackend._lose, RayBackend._result

    def timed_lose(self, slot, error, lost_tasks):
        lost.append(time.monotonic())
        return lose(self, slot, error, lost_tasks)

    def timed_result(self, call, retry):
        out = result(self, call, retry)
        results.append((time.monotonic(), call.slot.started))
        return out

    RayBackend._lose, RayBackend._result = timed_lose, timed_result  # type: ignore[method-assign]
    try:
        tasks: list = list(range(200))
        tasks[20] = str(slow.parent / "die-once")
        start = time.monotonic()
        got = backend.map(tasks)
        report["slow_map_s"] = time.monotonic() - start
        want = [Parts(6).run(t) for t in range(200)]
        want[20] = (tasks[20], 6)
        report["slow_map_same"] = got == want
        report["failures_after_slow"] = backend.failures()
        report["results_while_starting"] = (
            sum(0 < t - lost[0] < 7.5 for t, _ in results) if lost else 0
        )
        report["after_slow"] = backend.broadcast("add", 0)
        up_by = time.monotonic() + 60
        while not all(backend._ready(s) for s in backend._slots) and time.monotonic() < up_by:
            time.sleep(0.2)
        report["after_started"] = backend.broadcast("add", 0)
        # the replacement's 8 s build is no task's time: the deadline did not grow with it
        report["slowest_task_s"] = max(backend._deadline.answers["task"])
    finally:
        RayBackend._lose, RayBackend._result = lose, result  # type: ignore[method-assign]


def _lose_a_node_then_add_one(cluster, run_dir: Path, report: dict, cpus: int = 1) -> None:
    from es_atari.core import runlog

    def logged(n: int) -> None:
        deadline = time.time() + 240
        while runlog.logged_generations(run_dir) < n and time.time() < deadline:
            time.sleep(0.05)

    logged(2)
    time.sleep(0.3)  # generation 2 is under way
    cluster.remove_node(next(iter(cluster.worker_nodes)))
    report["removed"] = time.time()
    # the CPUs come back, on a new node (`ray start`: Cluster.add_node must run in the main
    # thread; the namespace ends its processes with the others)
    ray = Path(sys.executable).parent / "ray"
    started = subprocess.run(
        [
            str(ray),
            "start",
            f"--address={cluster.address}",
            f"--num-cpus={cpus}",
            "--disable-usage-stats",
        ],
        capture_output=True,
        text=True,
    )
    report["added"] = started.returncode == 0 or started.stderr[-2000:]


def _deadlines(address: str, run_dir: Path, report: dict) -> None:
    """A hung broadcast, then a replacement with no CPU to start on (2 actors, 1 per node)."""
    import os
    import signal

    import ray

    from es_atari.core.backends import make_backend
    from es_atari.core.backends.recovery import Deadline

    from .test_ray_workers import Blocker, Parts

    run_dir.mkdir(parents=True, exist_ok=True)
    deadline = Deadline(factor=5, minimum=2.0, first=60.0)
    backend = make_backend("ray", Parts, None, max_failures=3, address=address, deadline=deadline)
    try:
        for _ in range(3):  # the phase timed: a few milliseconds each
            backend.broadcast("hang", "")
        started = time.monotonic()
        report["hung_answers"] = backend.broadcast("hang", str(run_dir / "hang-once"))
        report["hung_s"] = round(time.monotonic() - started, 1)
        report["hung_failures"] = backend.failures()
        backend.map(list(range(20)))
        report["slowest_timed_s"] = max(max(deadline.answers[p]) for p in ("task", "hang"))
        # the CPU an actor frees goes to a blocker asked for first: its replacement finds none
        blocker = ray.remote(num_cpus=1)(Blocker).remote()
        victim = backend._slots[-1]
        os.kill(ray.get(victim.where)[2], signal.SIGKILL)
        ray.get(blocker.ready.remote(), timeout=60)
        backend.map(list(range(20)))  # the death found, a replacement launched (pending)
        report["unplaced_started"] = backend._slots[-1].started
        started = time.monotonic()
        report["unplaced_answers"] = backend.broadcast("hang", "")
        report["unplaced_s"] = round(time.monotonic() - started, 1)
        while backend.workers > 1 and time.monotonic() - started < 120:
            time.sleep(0.5)
            backend.broadcast("hang", "")  # each round looks at the starting one's deadline
        report["dropped_s"] = round(time.monotonic() - started, 1)
        report["workers_after"] = backend.workers
        backend.failures()
    finally:
        backend.close()


def main(name: str, run_dir: str) -> None:
    shapes = {
        "calls": (2, 1, 1),
        "node": (1, 2, 1),
        "node_pools": (2, 2, 2),
        "deadlines": (1, 1, 1),
    }
    head_cpus, nodes, k = shapes[name]
    with loopback_cluster(run_dir, head_cpus, nodes, node_cpus=k) as (cluster, report):
        if name in ("calls", "deadlines"):
            {"calls": _calls, "deadlines": _deadlines}[name](cluster.address, Path(run_dir), report)
            return
        from es_atari.core.loop import train

        threading.Thread(
            target=_lose_a_node_then_add_one,
            args=(cluster, Path(run_dir), report, k),
            daemon=True,
        ).start()
        overrides = ("backend=ray", f"backend.address={cluster.address}")
        overrides += (f"backend.replicas_per_actor={k}",)
        config = make_config(*SMOKE, *overrides, f"budget.generations={GENERATIONS}")
        train(config, Path(run_dir))


if __name__ == "__main__":
    main(*sys.argv[1:])
