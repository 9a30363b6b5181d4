from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest
from omegaconf import DictConfig

from es_atari.core import runlog
from es_atari.core.config import compose

ROOT = Path(__file__).resolve().parents[1]
# The interpreter a stopped run tells the user to continue with (es_atari/core/rundir.py)
PYTHON = os.path.relpath(sys.executable, ROOT)


@pytest.fixture(scope="session", autouse=True)
def noise_cache(tmp_path_factory) -> Path:
    """Tests build their tiny noise tables in a private cache, never in the user's."""
    path = tmp_path_factory.mktemp("noise-cache")
    os.environ["ES_ATARI_CACHE"] = str(path)
    return path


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
