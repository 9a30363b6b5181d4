from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import DictConfig

from es_atari.core.config import compose

ROOT = Path(__file__).resolve().parents[1]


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
