"""backend=ray on a real 2-node Ray cluster (ray.cluster_utils.Cluster: a head and a second
node of 1 CPU each), on loopback only.

Each test's Ray part runs in a subprocess of its own, `python -m tests.test_ray <scenario>`,
inside new network, PID and mount namespaces (`unshare --net --pid --fork --kill-child
--mount-proc`) where only `lo` is up and /tmp/ray is a tmpfs of its own: Ray binds 127.0.0.1 and
nothing else, its session directory and /tmp/ray/ray_current_cluster are the namespace's, and
when the subprocess ends, or is killed at its timeout, the kernel ends every process of its
cluster with it and frees the tmpfs. The cluster is also shut down in a `finally` of the
scenario. The driver there writes its run directory where the test reads it; the reference it
must match is a serial run made here. Nothing of a cluster is shared with another (ports,
/tmp/ray, processes; the shared-gradient files in /dev/shm are named by the run directory), so
under `make test` (pytest-xdist) clusters run side by side: tests/conftest.py deals the tests
marked `cluster` (needs_cluster) into one xdist_group per core.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pandas as pd
import pytest

from . import test_mujoco_training
from .conftest import ROOT, cluster_slot, made_once, make_config

# A test that starts a Ray cluster (through in_namespace): skipped where none can start, and
# under pytest-xdist in one of a group per core, started first (tests/conftest.py)
needs_cluster = pytest.mark.cluster

SMOKE = ("budget=smoke", "game=Pong", "seed=0", "evaluate.at_end=false", "checkpoint.every=2")
GENERATIONS = 5
# Table 1's path (the MLP policy, observation statistics merged from every actor's increments):
# the smoke run of test_mujoco_training, without its final evaluation
MUJOCO_SMOKE = (*test_mujoco_training.SMOKE, "evaluate.at_end=false")


def in_namespace(
    module: str, scenario: str, *args: str, timeout: float = 240
) -> subprocess.CompletedProcess:
    """`python -m module scenario *args` in new network, PID and mount namespaces, only `lo` up
    and a tmpfs of its own on /tmp/ray (Ray's sessions and ray_current_cluster): the kernel ends
    every process of its cluster with it, and no other cluster, a test's or the machine's, is
    seen there. It must succeed."""
    # --mount-proc is a new mount namespace, its mounts private (unshare's default propagation):
    # the tmpfs is seen by nothing outside it, and goes with its last process
    own = "mkdir -p /tmp/ray && mount -t tmpfs -o mode=1777 none /tmp/ray && ip link set lo up"
    command = [
        *("unshare", "--net", "--pid", "--fork", "--kill-child", "--mount-proc"),
        *("sh", "-c", f'{own} && exec "$@"', "sh"),
        *(sys.executable, "-m", module, scenario, *args),
    ]
    # Ray's actors at the tests' niceness, not Ray's 15: under pytest-xdist beside other tests
    # (nice 0, in the same autogroup) they would get a few per cent of a contended core and
    # miss the deadlines the scenarios time
    env = {**os.environ, "RAY_worker_niceness": "0"}
    with cluster_slot():  # one cluster per core at once, across pytest-xdist's workers
        out = subprocess.run(
            command, cwd=ROOT, capture_output=True, text=True, timeout=timeout, env=env
        )
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    return out


def in_cluster(scenario: str, *args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return in_namespace("tests.test_ray", scenario, *args, timeout=timeout)


def shas(run_dir: Path) -> list[str]:
    df = pd.read_csv(run_dir / "progress.csv")
    assert df["generation"].tolist() == list(range(len(df)))
    return df["theta_sha256"].tolist()


@pytest.fixture(scope="module")
def serial(tmp_path_factory) -> Path:
    """Serial's run of the smoke config, once for all of the session's workers."""
    from es_atari.core.loop import train

    def run(d: Path) -> None:
        train(make_config(*SMOKE, "backend=serial", f"budget.generations={GENERATIONS}"), d / "run")

    return made_once(tmp_path_factory, "ray-serial", run) / "run"


@pytest.mark.parametrize(
    "override, needle",
    [
        ("backend.address=localhost", "null (start a local Ray), auto, host:port or ray://"),
        ("backend.address='http://h:1'", "backend.address='http://h:1' is invalid"),
        ("backend.actors=0", "backend.actors=0 is invalid; valid: an integer >= 1, or null"),
        ("backend.cpus_per_actor=0", "backend.cpus_per_actor=0.0 is invalid; valid: a finite"),
        ("backend.cpus_per_actor=nan", "backend.cpus_per_actor=nan is invalid"),
        ("backend.max_failures_per_generation=-1", "max_failures_per_generation=-1 is invalid"),
        ("backend.name=dask", "backend.name='dask' is invalid; valid: serial, pool, ray"),
    ],
)
def test_ray_settings_are_checked_in_one_line(override, needle):
    from omegaconf import OmegaConf

    from es_atari.core.config import ConfigError
    from es_atari.core.validation import validate

    with pytest.raises(ConfigError) as e:
        validate(OmegaConf.to_object(make_config("backend=ray", override)))
    assert needle in str(e.value) and "\n" not in str(e.value)
    for address in ("auto", "127.0.0.1:6379", "head-node:6379", "ray://10.0.0.1:10001"):
        validate(OmegaConf.to_object(make_config("backend=ray", f"backend.address={address}")))


@needs_cluster
@pytest.mark.slow
def test_two_node_cluster_matches_serial_refuses_a_table_unlike_the_drivers_and_sweeps(
    tmp_path, serial
):
    d = tmp_path / "run"
    out = in_cluster("train", str(d))
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["refused"].startswith("node 127.0.0.1: noise table ")
    assert "differs from the driver's" in report["refused"] and "\n" not in report["refused"]
    # more actors than the cluster holds: a setting to change, so no "Continue with"
    assert report["too_many"].startswith("3 actor(s) of backend.cpus_per_actor=1")
    assert report["too_many"].endswith("2 fit); valid: backend.actors <= 2")
    assert report["nodes"] == 2 and len(set(report["actor_nodes"])) == 2  # one actor per node
    assert shas(d) == shas(serial), out.stdout[-2000:]
    df = pd.read_csv(d / "progress.csv")
    assert (df["workers"] == 2).all() and (df["worker_failures"] == 0).all()
    assert (df["bytes_per_worker"] < 20_000).all()  # scalars only: theta is 4 MB
    assert json.loads((d / "status.json").read_text())["state"] == "finished"
    # sweeps: joblib jobs side by side, each the driver of its own actors on the cluster
    sweep = report["sweep"]
    assert sweep["returncodes"] == [0, 0] and sweep["rows"] == [2, 2], sweep
    assert sweep["not retrained"] == 2 and sweep["unchanged"]


@needs_cluster
@pytest.mark.slow
def test_an_actor_killed_mid_generation_costs_nothing(tmp_path, serial):
    d = tmp_path / "run"
    out = in_cluster("kill", str(d))
    report = json.loads((tmp_path / "report.json").read_text())
    # a broadcast is answered by the actors up, one still starting takes it after its replay
    assert report["map"] and set(report["broadcast"]) == {8} and report["failures"] >= 2
    assert report["after_started"] == [8, 8], report
    line = _one_failure(d, serial, out, f"(pid {report['killed']} on 127.0.0.1) died")
    assert "task(s) dealt again" in line and "started in its place, replaying" in line


def _one_failure(d: Path, serial: Path, out: subprocess.CompletedProcess, says: str) -> str:
    """The run's parameters are serial's, one failure is counted, and the log line that says
    `says` about it."""
    assert shas(d) == shas(serial)
    df = pd.read_csv(d / "progress.csv")
    assert df["worker_failures"].sum() == 1, df["worker_failures"].tolist()
    (line,) = [x for x in (out.stdout + out.stderr).splitlines() if says in x]
    return line


@needs_cluster
@pytest.mark.slow
def test_an_actor_stopped_mid_generation_costs_one_failure_and_the_deadline(tmp_path, serial):
    d = tmp_path / "run"
    out = in_cluster("stop", str(d), timeout=420)
    stopped = json.loads((tmp_path / "report.json").read_text())["killed"]
    line = _one_failure(d, serial, out, f"(pid {stopped} on 127.0.0.1) was silent")
    assert "killed as hung" in line and "task(s) dealt again" in line


@needs_cluster
@pytest.mark.slow
def test_sigterm_under_ray_stops_with_a_checkpoint_and_resumes_bit_for_bit(tmp_path, serial):
    d = tmp_path / "run"
    in_cluster("sigterm", str(d), timeout=420)
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["returncode"] == 128 + signal.SIGTERM, report["stderr"]  # 143, as on the pool
    assert "Traceback" not in report["stderr"] and "Continue with" in report["stderr"]
    assert report["state"] == "interrupted"
    assert report["checkpoint"] == report["logged"] >= 1  # a checkpoint at the stop
    assert report["resumed"] == 0 and shas(d) == shas(serial)


@needs_cluster
@pytest.mark.slow
def test_a_mujoco_run_on_the_cluster_matches_serial(tmp_path):
    from es_atari.core.loop import train

    reference = train(make_config(*MUJOCO_SMOKE, "backend=serial"), tmp_path / "serial")
    d = tmp_path / "run"
    out = in_cluster("mujoco", str(d))
    assert len(shas(d)) == 3 and shas(d) == shas(reference), out.stdout[-2000:]
    obstat = [json.loads((r / "obstat_final.json").read_text()) for r in (d, reference)]
    assert obstat[0] == obstat[1] and obstat[0]["count"] > 100
    df = pd.read_csv(d / "progress.csv")
    assert (df["workers"] == 2).all() and (df["worker_failures"] == 0).all()


# --- what runs inside the namespace ---------------------------------------------------------


def _actor_pids() -> list[int]:
    import psutil

    found = []
    for p in psutil.process_iter(["cmdline"]):
        with_title = " ".join(p.info["cmdline"] or [])
        if with_title.startswith("ray::Shell"):
            found.append(p.pid)
    return sorted(found)


def _kill_an_actor_mid_generation(
    run_dir: Path, report: dict, signum: int = signal.SIGKILL
) -> None:
    deadline = time.time() + 180
    progress = run_dir / "progress.csv"
    while time.time() < deadline:
        if progress.exists() and len(progress.read_text().splitlines()) - 1 >= 2:
            break
        time.sleep(0.05)
    time.sleep(0.3)  # generation 2 is under way
    victim = _actor_pids()[-1]
    report["killed"] = victim
    os.kill(victim, signum)


def _sweep_twice(address: str, sweep_dir: Path) -> dict:
    """A 2-game smoke sweep, 2 jobs at once (joblib), each a driver of 1 actor on the cluster;
    then the same command again, which must retrain nothing."""
    sweep = [
        *("+sweep=quick", "budget=smoke", "game=Pong,Breakout", "+launcher=parallel"),
        *("backend=ray", f"backend.address={address}", "backend.actors=1"),
        *("budget.generations=2", "evaluate.at_end=false", f"hydra.sweep.dir={sweep_dir}"),
    ]
    logs = [sweep_dir / game / "seed=0" / "progress.csv" for game in ("Pong", "Breakout")]
    out: dict = {"returncodes": []}
    for _ in range(2):
        done = subprocess.run(
            [sys.executable, "-m", "es_atari", *sweep], capture_output=True, text=True, cwd=ROOT
        )
        out["returncodes"].append(done.returncode)
        out.setdefault("logs", [(p.stat().st_mtime_ns, p.read_text()) for p in logs])
    out["unchanged"] = out.pop("logs") == [(p.stat().st_mtime_ns, p.read_text()) for p in logs]
    out["not retrained"] = (done.stdout + done.stderr).count("not retrained")
    out["rows"] = [len(p.read_text().splitlines()) - 1 for p in logs]
    return out


def _sigterm_then_resume(run_dir: Path, address: str, report: dict) -> None:
    from es_atari.core import checkpoint, runlog

    cli = [
        *(sys.executable, "-m", "es_atari", *SMOKE, "backend=ray", f"backend.address={address}"),
        *(f"budget.generations={GENERATIONS}", f"hydra.run.dir={run_dir}"),
    ]
    proc = subprocess.Popen(
        cli, cwd=ROOT, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    deadline = time.time() + 240
    while runlog.logged_generations(run_dir) < 1 and proc.poll() is None:
        assert time.time() < deadline, "no generation logged in 240 s"
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=240)
    report.update(returncode=proc.returncode, stderr=err[-3000:])
    report["state"] = runlog.read_json(run_dir / runlog.STATUS_FILE)["state"]
    report["checkpoint"] = checkpoint.checkpoints(run_dir)[-1]
    report["logged"] = runlog.logged_generations(run_dir)
    report["resumed"] = subprocess.run(cli, cwd=ROOT, capture_output=True, timeout=300).returncode


def _scenario(name: str, run_dir: Path, address: str, report: dict) -> None:
    import functools

    import ray

    from es_atari.core.backends import WorkerError, make_backend
    from es_atari.core.loop import train
    from es_atari.core.noise import verify_table

    from .workers import Counter

    if name == "stop":  # an actor alive and silent mid-run: the deadline, not a hang
        threading.Thread(
            target=_kill_an_actor_mid_generation,
            args=(run_dir, report, signal.SIGSTOP),
            daemon=True,
        ).start()
        train(
            make_config(
                *SMOKE,
                "backend=ray",
                f"backend.address={address}",
                f"budget.generations={GENERATIONS}",
                "backend.deadline_s=20",
            ),
            run_dir,
        )
        return
    if name == "sigterm":  # the command line, stopped as a scheduler stops a job, then resumed
        _sigterm_then_resume(run_dir, address, report)
        return
    if name == "mujoco":  # 2 actors, one per node, as in "train"
        train(make_config(*MUJOCO_SMOKE, "backend=ray", f"backend.address={address}"), run_dir)
        return
    config = make_config(
        *SMOKE,
        "backend=ray",
        f"backend.address={address}",
        f"budget.generations={GENERATIONS}",
    )
    if name == "train":
        from es_atari.core.rundir import TrainingStopped

        too_many = make_config(
            *SMOKE, "backend=ray", f"backend.address={address}", "backend.actors=3"
        )
        try:
            train(too_many, run_dir.parent / "too-many")
        except TrainingStopped as e:
            report["too_many"] = str(e)
        noise = config.es.noise
        unlike = functools.partial(verify_table, noise.cache_dir, noise.size, noise.seed, "0" * 64)
        try:
            make_backend("ray", Counter, None, node_setup=unlike, address=address)
        except WorkerError as e:
            report["refused"] = str(e)
        ray.init(address=address, log_to_driver=False)
        report["nodes"] = len([n for n in ray.nodes() if n["Alive"]])
        backend = make_backend("ray", Counter, None)
        report["actor_nodes"] = [slot.node for slot in backend._slots]
        backend.close()
        ray.shutdown()
        report["sweep"] = _sweep_twice(address, run_dir.parent / "sweep")
    else:  # first the replay on actors, with a worker whose state is one number
        from .workers import restart

        # two deliberate deaths; room for one more that a loaded 2-core machine can cause (Ray
        # once lost a replacement actor with SYSTEM_ERROR in CI: recovered, but over a budget
        # of 2). Each death must still be recovered exactly.
        backend = make_backend(
            "ray", Counter, None, max_failures=4, restart=restart, address=address
        )
        backend.broadcast("add", 5)
        backend.call("checkpoint", 5)
        backend.broadcast("add", 2)
        tasks = [("sleep", i) for i in range(6)]
        tasks[3] = ("die", str(run_dir.parent / "a"))
        report["map"] = backend.map(tasks) == [(7, t) for t in tasks]
        report["broadcast"] = backend.broadcast("add", 1, str(run_dir.parent / "b"))
        report["failures"] = backend.failures()
        up_by = time.monotonic() + 120  # a replacement still starting took it behind its replay
        while not all(backend._ready(s) for s in backend._slots) and time.monotonic() < up_by:
            time.sleep(0.2)
        report["after_started"] = backend.broadcast("add", 0)
        backend.close()
        threading.Thread(
            target=_kill_an_actor_mid_generation, args=(run_dir, report), daemon=True
        ).start()
    train(config, run_dir)


@contextlib.contextmanager
def loopback_cluster(
    run_dir: str, head_cpus: int, nodes: int, node_cpus: int = 1
) -> Iterator[tuple[Any, dict]]:
    """A ray.cluster_utils.Cluster of a head and `nodes` nodes of `node_cpus`, and the scenario's
    report, written beside `run_dir` (report.json) and the cluster shut down however it ends."""
    import logging

    from ray.cluster_utils import Cluster

    logging.basicConfig(level=logging.INFO, format="%(message)s", stream=sys.stdout)
    started = time.time()
    cluster = Cluster(
        initialize_head=True, head_node_args={"num_cpus": head_cpus, "include_dashboard": False}
    )
    report: dict = {}
    try:
        for _ in range(nodes):
            cluster.add_node(num_cpus=node_cpus)
        cluster.wait_for_nodes()
        report["cluster_s"] = round(time.time() - started, 1)
        yield cluster, report
    finally:
        Path(run_dir).parent.mkdir(parents=True, exist_ok=True)
        (Path(run_dir).parent / "report.json").write_text(json.dumps(report))
        cluster.shutdown()


def main(name: str, run_dir: str) -> None:
    with loopback_cluster(run_dir, head_cpus=1, nodes=1) as (cluster, report):
        _scenario(name, Path(run_dir), cluster.address, report)


if __name__ == "__main__":
    main(*sys.argv[1:])
