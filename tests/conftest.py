from __future__ import annotations

import contextlib
import fcntl
import importlib.util
import os
import shutil
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pandas as pd
import pytest
from omegaconf import DictConfig

from es_atari.core import runlog
from es_atari.core.config import compose

ROOT = Path(__file__).resolve().parents[1]
# The interpreter a stopped run tells the user to continue with (es_atari/core/rundir.py: its
# path from the run's directory, here ROOT, or the absolute one where that climbs out of it, as
# for a git worktree using another checkout's venv)
PYTHON = os.path.relpath(sys.executable, ROOT)
PYTHON = sys.executable if PYTHON.startswith("..") else PYTHON


# --- the suite under pytest-xdist (`make test`: -n auto --dist loadgroup) ---------------------

# Where a test marked `cluster` (tests/test_ray.py's needs_cluster) can start its Ray cluster: in
# new network, PID and mount namespaces (tests/test_ray.py's in_namespace)
CLUSTERS = bool(
    os.geteuid() == 0
    and shutil.which("unshare")
    and shutil.which("ip")
    and importlib.util.find_spec("ray")
)
CORES = len(os.sched_getaffinity(0))
# Ray clusters that run at once, one per core: more overload a 2-core machine (Ray's nodes time
# out starting, "GCS has become overloaded", and the scenarios' deadlines pass)
CLUSTER_SLOTS = CORES
# Memory that one worker may need at once: a test's Ray cluster of two nodes with pools of
# replicas takes up to about 4 GiB
WORKER_MEMORY = 4 << 30
# The directory the session's pytest-xdist workers share (made_once, cluster_slot)
SHARED_ENV = "ES_ATARI_TEST_SHARED"


@pytest.hookimpl(optionalhook=True)  # pytest-xdist's hook: unknown under -p no:xdist
def pytest_xdist_auto_num_workers(config: pytest.Config) -> int:
    """`-n auto`: two workers per core (as many as memory holds at WORKER_MEMORY each). Much of
    the suite's time is tests that wait (a cluster's start, deadlines that must pass, a child's
    signals), so one worker per core leaves the cores idle for much of it.
    PYTEST_XDIST_AUTO_NUM_WORKERS overrides it, as it does pytest-xdist's own count."""
    if os.environ.get("PYTEST_XDIST_AUTO_NUM_WORKERS"):
        return int(os.environ["PYTEST_XDIST_AUTO_NUM_WORKERS"])
    memory = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    return max(1, min(2 * CORES, memory // WORKER_MEMORY))


@pytest.hookimpl(trylast=True)  # after pytest-xdist's own, which reads the xdist_group marks
def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Tests marked `cluster` are skipped where no cluster can start. On pytest-xdist's workers
    (which each collect the same items in the same order) they are dealt round-robin into
    CLUSTER_SLOTS xdist_groups, `cluster-0`, `cluster-1`, ... (a test with an xdist_group of its
    own keeps it): `--dist loadgroup` runs each group on one worker, one test after another,
    and deals the groups first, so the clusters start at once, one per core, while the other
    workers take the rest; then the `slow` tests, then the others, each in collection order."""
    clusters = [item for item in items if item.get_closest_marker("cluster")]
    on_a_worker = hasattr(config, "workerinput")
    for i, item in enumerate(clusters):
        if not CLUSTERS:
            reason = "needs ray, and root, unshare and ip: test clusters run in namespaces"
            item.add_marker(pytest.mark.skip(reason=reason))
        elif on_a_worker and not item.get_closest_marker("xdist_group"):
            item.add_marker(pytest.mark.xdist_group(f"cluster-{i % CLUSTER_SLOTS}"))
    if on_a_worker:
        for item in items:
            _group_in_nodeid(item)
        items.sort(key=lambda item: item.get_closest_marker("slow") is None)


def _group_in_nodeid(item: pytest.Item) -> None:
    """`--dist loadgroup` reads a test's group from its nodeid, `<nodeid>@<group>`, which
    pytest-xdist (3.8.0) writes as item._nodeid; pytest 9.2 keeps the nodeid in item._id (a
    NodeId) instead, so that write is lost and loadgroup silently groups nothing
    (pytest-dev/pytest-xdist#1386). The suffix is written here where it is missing."""
    names = {
        str(mark.args[0] if mark.args else mark.kwargs.get("name", "default"))
        for mark in item.iter_markers("xdist_group")
    }
    suffix = "@" + "_".join(sorted(names))
    if not names or item.nodeid.endswith(suffix) or not hasattr(item, "_id"):
        return  # no group, pytest-xdist wrote it, or a pytest whose _nodeid it writes
    from _pytest.nodeid import NodeId

    item._id = NodeId.parse(item.nodeid + suffix)


@pytest.fixture(scope="session", autouse=True)
def noise_cache(tmp_path_factory) -> Path:
    """Tests build their tiny noise tables in a private cache, never in the user's."""
    path = tmp_path_factory.mktemp("noise-cache")
    os.environ["ES_ATARI_CACHE"] = str(path)
    return path


def session_dir(tmp_path_factory) -> Path:
    """The session's directory, shared by its pytest-xdist workers (the parent of each one's
    basetemp, which pytest-xdist makes for the session); without pytest-xdist, the basetemp."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


@pytest.fixture(scope="session", autouse=True)
def shared_dir(tmp_path_factory) -> Path:
    """session_dir, named in the environment for cluster_slot."""
    path = session_dir(tmp_path_factory)
    os.environ[SHARED_ENV] = str(path)
    return path


def made_once(tmp_path_factory, name: str, make: Callable[[Path], object]) -> Path:
    """The directory `name` that `make(directory)` filled, once per test session: under
    pytest-xdist once for all its workers (the first makes it, under a lock; the others wait for
    it, then read it), where each worker would otherwise make its own, and again whenever its
    tests of a module are not one after another."""
    root = session_dir(tmp_path_factory)
    made = root / f"made-{name}"
    with open(root / f"made-{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # released when the file closes, however it ends
        if not (made / ".made").exists():
            shutil.rmtree(made, ignore_errors=True)  # a worker's that failed part way
            made.mkdir()
            make(made)
            (made / ".made").touch()
    return made


@contextlib.contextmanager
def cluster_slot() -> Iterator[None]:
    """One of the session's CLUSTER_SLOTS places for a Ray cluster (tests/test_ray.py's
    in_namespace holds one while its cluster runs), waited for while all are taken: at most one
    cluster per core at once, whichever workers run them, even where the `cluster-<n>` groups
    do not hold (a test file with an xdist_group of its own, a pytest-xdist without loadgroup)."""
    shared = os.environ.get(SHARED_ENV)
    if not shared:  # outside this suite's session
        yield
        return
    while True:
        for i in range(CLUSTER_SLOTS):
            with open(Path(shared) / f"cluster-slot-{i}.lock", "w") as slot:
                try:
                    fcntl.flock(slot, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except BlockingIOError:
                    continue  # taken: the next
                yield  # held until the cluster's namespace has ended; closing the file frees it
                return
        time.sleep(0.5)


def make_config(*overrides: str) -> DictConfig:
    return compose(overrides)


def python_m(*args: str, timeout: float = 300, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    """`python -m <args>` from the repository root, its output captured as text."""
    return subprocess.run(
        [sys.executable, "-m", *args], capture_output=True, text=True, cwd=cwd, timeout=timeout
    )


def pool_worker_pids(driver_pid: int) -> list[int]:
    """The pids of a driver's pool workers: the children of its fork server
    (es_atari/core/backends/pool.py), oldest first."""
    import psutil

    workers = []
    for child in psutil.Process(driver_pid).children(recursive=True):
        try:
            if "forkserver" in " ".join(child.parent().cmdline()):
                workers.append(child)
        except (psutil.NoSuchProcess, AttributeError):  # gone meanwhile
            continue
    return [p.pid for p in sorted(workers, key=lambda p: p.create_time())]


# --- a smoke Pong run from the command line, as a user starts one ------------------------------

BASE = (  # one worker, a checkpoint every generation, no evaluation at the end
    "budget=smoke",
    "game=Pong",
    "seed=0",
    "backend=pool",
    "backend.workers=1",
    "evaluate.at_end=false",
    "checkpoint.every=1",
)


def command(run_dir: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "es_atari", *BASE, *extra, f"hydra.run.dir={run_dir}"]


def run_cli(run_dir: Path, *extra: str, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run(
        command(run_dir, *extra), capture_output=True, text=True, cwd=ROOT, timeout=timeout
    )


def shas(run_dir: Path) -> list[str]:
    df = pd.read_csv(run_dir / runlog.PROGRESS_FILE)
    assert df["generation"].tolist() == list(range(len(df)))  # no duplicate or missing rows
    return df["theta_sha256"].tolist()
