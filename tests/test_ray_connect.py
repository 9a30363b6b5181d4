"""A cluster user's first mistakes with backend=ray, each answered in one line within seconds:
an address nothing answers at, one that answers but is no Ray cluster, `auto` with no cluster,
a stop while connecting, nodes whose CPUs the actors do not divide, a node of other versions,
and a node that does not share the run directory.

As in tests/test_ray.py, each scenario runs in a subprocess of its own,
`python -m tests.test_ray_connect <scenario>`, inside new network and PID namespaces where only
`lo` is up; the kernel ends every process of it with it, and clusters are shut down in a
`finally`. Every scenario ends by checking that no Ray process of its own is left.
"""

from __future__ import annotations

import functools
import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .conftest import ROOT
from .test_ray import in_namespace, loopback_cluster, needs_cluster

CLI = (
    *("budget=smoke", "game=Pong", "seed=0", "evaluate.at_end=false", "backend=ray"),
    "budget.generations=2",
)
RAY_PROCESSES = ("raylet", "gcs_server", "ray::", "dashboard", "log_monitor")


def report_of(scenario: str, tmp_path: Path, timeout: float = 240) -> dict:
    in_namespace("tests.test_ray_connect", scenario, str(tmp_path / "run"), timeout=timeout)
    return json.loads((tmp_path / "report.json").read_text())


@needs_cluster
@pytest.mark.slow
def test_an_address_that_does_not_answer_is_refused_in_one_line_and_starts_no_ray(tmp_path):
    report = report_of("refused", tmp_path)
    for case in ("dead port", "dead ray://", "not ray", "auto", "stale auto"):
        got = report[case]
        assert got["returncode"] == 1 and got["seconds"] < 60, (case, got)
        assert "Traceback" not in got["stderr"] and "Started a local Ray" not in got["stderr"]
        assert got["state"] == "failed", (case, got)
    line = report["dead port"]["error"]
    assert line.startswith("error: backend.address=127.0.0.1:6399: nothing answered at ")
    assert "(connection refused; tried for 3 s, backend.connect_timeout_s)" in line
    assert "nothing answered at 127.0.0.1:10001" in report["dead ray://"]["error"]
    assert "accepts connections but no Ray cluster answered in 3 s" in report["not ray"]["error"]
    assert "backend.address=auto: no Ray cluster runs on this machine" in report["auto"]["error"]
    stale = report["stale auto"]["error"]
    assert "backend.address=auto (resolved by Ray to 127.0.0.1:6398): nothing answered" in stale
    # a stop while connecting is at once, the run interrupted (exit 128 + the signal)
    for name, signum in (("sigterm", signal.SIGTERM), ("sigint", signal.SIGINT)):
        got = report[name]
        assert got["returncode"] == 128 + signum and got["after_signal_s"] < 10, (name, got)
        assert got["state"] == "interrupted" and "Traceback" not in got["stderr"], got
        assert "while connecting to the Ray cluster at 127.0.0.1:" in got["stderr"]
    assert report["ray_processes"] == [], report["ray_processes"]


@needs_cluster
@pytest.mark.slow
def test_uneven_nodes_are_placed_or_refused_in_seconds_and_other_versions_refused(tmp_path):
    report = report_of("placement", tmp_path)
    # nodes of 1 and 3 CPUs, a pool of 2 replicas per actor: one actor fits
    fit = report["fit"]
    assert fit["actors"] == 1 and fit["seconds"] < 30, fit
    assert (
        "1 actor(s) of 2 CPU(s) (backend.replicas_per_actor=2 x backend.cpus_per_actor=1)"
        in fit["log"]
    )
    assert "2 CPU(s) stay idle (backend.placement=fit)" in fit["log"], fit["log"]
    assert "replicas per node: 127.0.0.1: 2 (1 actor(s))" in fit["log"]
    for case in ("all", "too many"):
        assert report[case]["seconds"] < 10 and "\n" not in report[case]["error"], report[case]
    assert "would leave 2 of the cluster's 4 CPUs idle" in report["all"]["error"]
    assert ": 1 CPU(s), 127.0.0.1 (" in report["all"]["error"]  # each node's CPUs named
    assert "valid: backend.replicas_per_actor=1, or backend.placement=fit" in report["all"]["error"]
    assert report["too many"]["error"].endswith("1 fit); valid: backend.actors <= 1")
    versions = report["versions"]
    assert versions.startswith("node 127.0.0.1 has other versions than the driver: numpy "), (
        versions
    )
    assert "(the driver: 0.0.0)" in versions and "\n" not in versions
    assert report["ray_processes"] == [], report["ray_processes"]


@needs_cluster
@pytest.mark.slow
def test_a_run_directory_a_node_does_not_share_is_one_line_naming_the_path(tmp_path):
    report = report_of("unshared", tmp_path)
    line = report["error"]
    assert report["returncode"] == 1 and "Traceback" not in report["stderr"], report
    assert line.startswith("error: node 127.0.0.1: actor "), line
    assert "could not build its worker: FileNotFoundError" in line
    assert str(tmp_path / "run") in line and "on a file system every node shares" in line
    assert "Continue with" not in line and "Start it again" not in line
    assert report["ray_processes"] == [], report["ray_processes"]


# --- what runs inside the namespace ---------------------------------------------------------


def _ray_processes() -> list[str]:
    import psutil

    found = []
    for p in psutil.process_iter(["cmdline"]):
        line = " ".join(p.info["cmdline"] or [])
        if any(name in line for name in RAY_PROCESSES):
            found.append(line[:120])
    return found


def _cli(run_dir: Path, *extra: str, stop: int | None = None) -> dict:
    """The command line, as a user types it; with `stop`, that signal once it is connecting."""
    from es_atari.core import runlog

    command = [sys.executable, "-m", "es_atari", *CLI, *extra, f"hydra.run.dir={run_dir}"]
    started = time.monotonic()
    proc = subprocess.Popen(
        command, cwd=ROOT, text=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
    )
    out: dict = {}
    if stop is not None:
        status = run_dir / runlog.STATUS_FILE
        while not status.exists() and proc.poll() is None:
            time.sleep(0.1)
        time.sleep(8.0)  # the replicas' set-up, then the connect that waits
        proc.send_signal(stop)
        out["signalled"] = time.monotonic()
    err, _ = proc.communicate(timeout=120)
    ended = time.monotonic()
    out.update(returncode=proc.returncode, seconds=round(ended - started, 1), stderr=err[-3000:])
    if stop is not None:
        out["after_signal_s"] = round(ended - out.pop("signalled"), 1)
    errors = [x for x in err.splitlines() if x.startswith("error:")]
    out["error"] = errors[-1] if errors else ""
    status = run_dir / runlog.STATUS_FILE
    out["state"] = json.loads(status.read_text())["state"] if status.exists() else None
    return out


def _refused(run_dir: Path, report: dict) -> None:
    silent = socket.create_server(("127.0.0.1", 6400))  # accepts, never speaks: no Ray there
    try:
        quick = ("backend.connect_timeout_s=3",)
        report["dead port"] = _cli(run_dir / "a", "backend.address=127.0.0.1:6399", *quick)
        report["dead ray://"] = _cli(run_dir / "b", "backend.address=ray://127.0.0.1:10001", *quick)
        report["not ray"] = _cli(run_dir / "c", "backend.address=127.0.0.1:6400", *quick)
        # auto: no cluster on this machine; then one whose record outlived it (Ray's
        # /tmp/ray/ray_current_cluster, here in the tmpfs of this namespace's own: in_namespace)
        assert not Path("/tmp/ray/ray_current_cluster").exists()
        report["auto"] = _cli(run_dir / "d", "backend.address=auto", *quick)
        Path("/tmp/ray/ray_current_cluster").write_text("127.0.0.1:6398")
        report["stale auto"] = _cli(run_dir / "g", "backend.address=auto", *quick)
        slow = ("backend.address=127.0.0.1:6400", "backend.connect_timeout_s=120")
        report["sigterm"] = _cli(run_dir / "e", *slow, stop=signal.SIGTERM)
        report["sigint"] = _cli(run_dir / "f", *slow, stop=signal.SIGINT)
    finally:
        silent.close()


def _placement(run_dir: Path, report: dict) -> None:
    """A head of 1 CPU and a node of 3; actors of a pool of 2 replicas."""
    import logging

    from es_atari.core.backends import CapacityError, NodeRefused, make_backend
    from es_atari.core.backends import ray_cluster as cluster

    from .test_ray_workers import Parts

    with loopback_cluster(str(run_dir), head_cpus=1, nodes=1, node_cpus=3) as (c, out):
        said: list[str] = []
        handler = logging.Handler()
        handler.emit = lambda r: said.append(r.getMessage())  # type: ignore[method-assign]
        logging.getLogger("es_atari").addHandler(handler)
        make = functools.partial(
            make_backend, "ray", Parts, address=c.address, replicas_per_actor=2
        )
        try:
            started = time.monotonic()
            backend = make(None, placement="fit")
            out["fit"] = {"actors": len(backend._slots), "log": "\n".join(said)}
            out["fit"]["seconds"] = round(time.monotonic() - started, 1)
            backend.close()
            for case, workers, placement in (("all", None, "all"), ("too many", 2, "fit")):
                started = time.monotonic()
                try:
                    make(workers, placement=placement).close()
                except CapacityError as e:
                    out[case] = {"error": str(e), "seconds": time.monotonic() - started}
            real = cluster.cluster_versions
            cluster.cluster_versions = lambda: {**real(), "numpy": "0.0.0"}  # the driver's
            try:
                make_backend("ray", Parts, None, address=c.address).close()
            except NodeRefused as e:
                out["versions"] = str(e)
            finally:
                cluster.cluster_versions = real
        finally:
            import ray

            ray.shutdown()
        report.update(out)


def _unshared(run_dir: Path, report: dict) -> None:
    """A node of its own mount namespace, the run directory's parent hidden under a tmpfs."""
    with loopback_cluster(str(run_dir), head_cpus=1, nodes=0) as (c, out):
        ray = Path(sys.executable).parent / "ray"
        hide = f'mount -t tmpfs none {run_dir.parent} && exec "$@"'
        node = [str(ray), "start", f"--address={c.address}", "--num-cpus=1", "--block"]
        joined = subprocess.Popen(["unshare", "--mount", "sh", "-c", hide, "sh", *node])
        try:
            _joined(c.address, nodes=2)  # the head and that node
            got = _cli(run_dir, f"backend.address={c.address}", "backend.actors=2")
            out.update(got)
        finally:
            joined.terminate()
            joined.wait(timeout=60)
        report.update(out)


def _joined(address: str, nodes: int, timeout: float = 120) -> None:
    """Wait until the cluster has `nodes` live nodes (a `ray start` node joins in its time)."""
    import ray

    ray.init(address=address, log_to_driver=False)
    try:
        deadline = time.time() + timeout
        while len([n for n in ray.nodes() if n["Alive"]]) < nodes:
            assert time.time() < deadline, f"fewer than {nodes} nodes joined in {timeout:.0f} s"
            time.sleep(0.2)
    finally:
        ray.shutdown()


def main(name: str, run_dir: str) -> None:
    report: dict = {}
    try:
        {"refused": _refused, "placement": _placement, "unshared": _unshared}[name](
            Path(run_dir), report
        )
    finally:
        time.sleep(1.0)  # a cluster's processes exit after its shutdown returns
        report["ray_processes"] = _ray_processes()
        Path(run_dir).parent.mkdir(parents=True, exist_ok=True)
        (Path(run_dir).parent / "report.json").write_text(json.dumps(report))


if __name__ == "__main__":
    main(*sys.argv[1:])
