"""Two faults of backend=ray, on real loopback Ray clusters: a whole node pool (the actor and
every process below it) stopped with SIGSTOP during a generation's tell, and the driver killed
with SIGKILL mid-run and then run again with the same command.

As in tests/test_ray.py, each test's Ray part runs in a subprocess of its own,
`python -m tests.test_ray_faults <scenario>`, inside new network and PID namespaces where only
`lo` is up, so that the kernel ends every process of the cluster with it. That subprocess is
the namespace's PID 1, so it is also its init: it runs the scenario in a child and reaps every
orphan, as init does on a machine (a zombie raylet would look alive to the processes that
watch it, and a zombie is no process left behind).
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import time
import traceback
from pathlib import Path

import pandas as pd
import pytest

from .conftest import ROOT, make_config
from .test_hashes import SMOKE_SHA256
from .test_ray import SMOKE, in_namespace, loopback_cluster, needs_cluster, shas

# tests/test_ray.py's smoke run, for the smoke budget's 3 generations: its parameters are
# serial's, SMOKE_SHA256 (tests/test_hashes.py), however its workers fail and it is resumed
GENERATIONS = len(SMOKE_SHA256)
STOP_AT = 1  # the generation whose tell finds a node pool stopped (its replay: generation 0's)
# Two node pools of 2 replicas. A tell's deadline is a few of its median answers, at least
# deadline_min_s: the default 60 s lowered, so that the stopped pool costs seconds here
POOLS = ("backend=ray", "backend.replicas_per_actor=2", "backend.deadline_min_s=5")
# What a bound made of deadlines adds to them: the driver's own steps between the calls it
# times (Ray's kill of the stopped actor, the replacement's launch), on 2 busy cores
SLACK_S = 5.0
# How long a process whose driver, actor or raylet was killed may take to end: its pipes close
# at once, but Ray's agents (dashboard, runtime env) of a raylet killed with its GCS first try
# to tell that GCS, for 60 s (ray/_private/utils.py, publish_error_to_driver)
ORPHANS_S = 60 + 20.0


def in_cluster(scenario: str, run_dir: Path, *args: str, timeout: float = 300) -> str:
    out = in_namespace("tests.test_ray_faults", scenario, str(run_dir), *args, timeout=timeout)
    return out.stdout + out.stderr


@needs_cluster
@pytest.mark.slow
def test_a_node_pool_stopped_whole_in_the_tell_costs_its_deadline_and_is_replaced(tmp_path):
    """Two node pools of 2 replicas, one per 2-CPU node; as generation STOP_AT's tell is sent,
    every process of one pool is stopped. It is found hung once the tell's deadline has
    passed, the whole tell takes no longer than the deadlines it is made of (the stopped
    call's, then its replacement's: start, replay, tell), the pool is killed and replaced,
    the run finishes with serial's parameters, and none of the stopped processes is left."""
    d = tmp_path / "run"
    out = in_cluster("tell", d)
    report = json.loads((tmp_path / "report.json").read_text())
    assert shas(d) == SMOKE_SHA256, out[-3000:]
    df = pd.read_csv(d / "progress.csv")
    failures = df["worker_failures"].tolist()
    assert failures[STOP_AT] == 1 and sum(failures) == 1, failures
    assert (df["workers"] == 4).all(), df["workers"].tolist()  # replaced, not dropped
    # every process of the pool: its actor, its fork server and the replicas below it
    actor, *below = report["stopped"]
    assert len(below) >= 3, report
    (line,) = [x for x in out.splitlines() if f"(pid {actor} on 127.0.0.1) was silent" in x]
    assert "killed as hung" in line and "started in its place, replaying 1 broadcast" in line
    deadline = report["deadline"]  # the driver's, as it found the pool hung
    assert deadline["tell"] <= report["silent_s"] <= deadline["tell"] + SLACK_S, report
    bound = 2 * deadline["tell"] + deadline["start"] + sum(deadline["replayed"]) + SLACK_S
    assert report["tell_s"] <= bound, report
    assert report["left"] == {}, report["left"]  # the clean-up's SIGCONT and SIGKILL came after


@needs_cluster
@pytest.mark.slow
@pytest.mark.parametrize("ray_at", ["cluster", "local"])
def test_the_driver_killed_then_the_same_command_resumes_and_leaves_no_process(tmp_path, ray_at):
    """`python -m es_atari ... backend=ray` SIGKILLed mid-generation (its checkpoint of
    generation 1 written), then the same command again: it resumes and finishes with serial's
    parameters. `cluster`: on a cluster that outlives the driver (backend.address); `local`:
    the driver started its own local Ray (backend.address=null), which must end with it.
    Either way no process of the run is left afterwards, and none of the namespace once its
    cluster is shut down."""
    d = tmp_path / "run"
    out = in_cluster("driver", d, ray_at, timeout=420)
    report = json.loads((tmp_path / "report.json").read_text())
    killed = report["killed"]
    assert killed["returncode"] == -signal.SIGKILL, killed  # it had not ended by itself
    assert killed["checkpoint"] >= 1 and killed["logged"] < GENERATIONS, killed
    again = report["again"]
    assert again["returncode"] == 0, again["output"] + out[-2000:]
    assert "resuming" in again["output"] and "Traceback" not in again["output"]
    assert shas(d) == SMOKE_SHA256
    assert report["run_left"] == {}, report  # no driver, actor or replica of the run
    assert report["left"] == {}, report  # nothing at all


# --- what runs inside the namespace ---------------------------------------------------------


def _processes() -> dict[int, str]:
    """Every process of the namespace but its init and this one, by pid: its command line
    (a zombie has ended: its parent has not read its status yet)."""
    found = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit() or int(entry.name) in (1, os.getpid()):
            continue
        with contextlib.suppress(OSError):
            state = (entry / "stat").read_text().rpartition(")")[2].split()[0]
            line = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            if state != "Z":
                found[int(entry.name)] = line.strip()
    return found


def _gone(pids: list[int] | None = None, since: float | None = None) -> dict[int, str]:
    """What is left of `pids` (None: of every process of the namespace) ORPHANS_S after
    `since` (a monotonic time; None: now), or as soon as none is."""
    deadline = (time.monotonic() if since is None else since) + ORPHANS_S
    while True:
        left = {p: c for p, c in _processes().items() if pids is None or p in pids}
        if not left or time.monotonic() > deadline:
            return left
        time.sleep(0.5)


def _pool_of(pid: int) -> list[int]:
    """An actor's pid and those of every process below it (its pool), the actor first."""
    import psutil

    return [pid, *(c.pid for c in psutil.Process(pid).children(recursive=True))]


def _stop_a_pool_in_the_tell(address: str, run_dir: Path, report: dict, stopped: list[int]) -> None:
    """Training on 2 node pools, one of them stopped whole at generation STOP_AT's tell, as
    the driver sends it; in `report` what the tell cost and the deadlines the driver held it
    to, in `stopped` the stopped pids (to let go of in any case)."""
    import ray

    from es_atari.core.backends.ray import RayBackend
    from es_atari.core.loop import train

    # node pools take the split and the tell in one call (RayBackend.split_then_broadcast)
    both, lose = RayBackend.split_then_broadcast, RayBackend._lose
    clock: dict[str, float] = {}

    def stopping(self, split, split_args, method, args):
        if method != "tell" or args[0] != STOP_AT or stopped:
            return both(self, split, split_args, method, args)
        stopped.extend(_pool_of(ray.get(self._slots[-1].where)[2]))
        for pid in stopped:  # the actor first: it takes no call while its pool is stopped
            os.kill(pid, signal.SIGSTOP)
        report["stopped"], clock["stopped"] = stopped, time.monotonic()
        try:
            return both(self, split, split_args, method, args)
        finally:
            report["tell_s"] = round(time.monotonic() - clock["stopped"], 2)

    def timed_lose(self, slot, error, lost_tasks):
        if "stopped" in clock and "silent_s" not in report:  # the stopped pool, found hung
            report["silent_s"] = round(time.monotonic() - clock["stopped"], 2)
            d = self._deadline  # the other pool's answer timed by now
            report["deadline"] = {
                "tell": d.seconds("tell"),
                "start": d.seconds("start"),
                "replayed": [d.seconds(call.method) for call in self._recovery.calls],
            }
        return lose(self, slot, error, lost_tasks)

    RayBackend.split_then_broadcast, RayBackend._lose = stopping, timed_lose  # type: ignore[method-assign]
    try:
        overrides = (*POOLS, f"backend.address={address}", f"budget.generations={GENERATIONS}")
        train(make_config(*SMOKE, *overrides), run_dir)
    finally:
        RayBackend.split_then_broadcast, RayBackend._lose = both, lose  # type: ignore[method-assign]


def _tell(run_dir: Path) -> None:
    with loopback_cluster(str(run_dir), head_cpus=2, nodes=1, node_cpus=2) as (cluster, report):
        stopped: list[int] = []
        try:
            _stop_a_pool_in_the_tell(cluster.address, run_dir, report, stopped)
            report["left"] = _gone(stopped)  # the run is over: none may be left
        finally:
            for pid in stopped:  # the test's own clean-up, whatever the run did
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGCONT)
                    os.kill(pid, signal.SIGKILL)


def _kill_the_driver_then_again(run_dir: Path, address: str | None, report: dict) -> None:
    """The command line SIGKILLed mid-generation, a checkpoint of generation 1 written; then
    the same command. What the two left once the second ended: `run_left` (of the processes
    that were not there before the first: the cluster's own outlive them)."""
    from es_atari.core import checkpoint, runlog

    at = [f"backend.address={address}"] if address else []  # none: a local Ray of its own
    cli = [
        *(sys.executable, "-m", "es_atari", *SMOKE, "checkpoint.every=1", "backend=ray", *at),
        *(f"budget.generations={GENERATIONS}", f"hydra.run.dir={run_dir}"),
    ]
    before, started = set(_processes()), time.monotonic()  # a cluster's own processes
    proc = subprocess.Popen(cli, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.time() + 240
    while not [g for g in checkpoint.checkpoints(run_dir) if g >= 1] and proc.poll() is None:
        assert time.time() < deadline, "no checkpoint of generation 1 in 240 s"
        time.sleep(0.05)
    time.sleep(0.5)  # generation 1 is under way
    proc.kill()
    killed = time.monotonic()
    _, err = proc.communicate(timeout=60)
    report["killed"] = {
        "returncode": proc.returncode,  # not -9: it ended by itself first
        "checkpoint": max(checkpoint.checkpoints(run_dir), default=-1),
        "logged": runlog.logged_generations(run_dir),
        "stderr": err.decode(errors="replace")[-2000:],
        "processes": _processes(),  # what the killed driver left at once, to read
        "seconds": round(time.monotonic() - started, 1),
    }
    if proc.returncode != -signal.SIGKILL:
        return
    started = time.monotonic()
    again = subprocess.run(cli, cwd=ROOT, capture_output=True, text=True, timeout=300)
    report["again"] = {"returncode": again.returncode, "output": again.stdout + again.stderr}
    report["again_s"] = round(time.monotonic() - started, 1)
    report["ended_with"] = _processes()  # as the command returned, to read
    # every process either command started, a local Ray's included, ends with it; a
    # cluster's own outlive both
    report["run_left"] = _gone([p for p in _processes() if p not in before], since=killed)
    report["gone_s"] = round(time.monotonic() - started - report["again_s"], 1)


def _driver(run_dir: Path, ray_at: str) -> None:
    if ray_at == "local":
        report: dict = {}
        try:
            _kill_the_driver_then_again(run_dir, None, report)
            report["left"] = report.get("run_left")
        finally:
            (run_dir.parent / "report.json").write_text(json.dumps(report))
        return
    with loopback_cluster(str(run_dir), head_cpus=1, nodes=1) as (cluster, report):
        _kill_the_driver_then_again(run_dir, cluster.address, report)
    report["left"] = _gone()  # the cluster shut down too
    (run_dir.parent / "report.json").write_text(json.dumps(report))


def _scenario(name: str, run_dir: str, *args: str) -> None:
    {"tell": _tell, "driver": _driver}[name](Path(run_dir), *args)


def _as_init(name: str, *args: str) -> int:
    """The scenario in a child of this process, PID 1 of its namespace, which reaps every
    process that ends there, as init does. The scenario's exit status."""
    sys.stdout.flush()
    sys.stderr.flush()
    child = os.fork()
    if child == 0:
        code = 1
        try:
            _scenario(name, *args)
            code = 0
        except BaseException:
            traceback.print_exc()
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
    while True:
        pid, status = os.wait()
        if pid == child:
            return os.waitstatus_to_exitcode(status)


if __name__ == "__main__":
    if os.getpid() == 1:
        sys.exit(_as_init(*sys.argv[1:]))
    _scenario(*sys.argv[1:])
