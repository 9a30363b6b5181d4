from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf"


@pytest.fixture(scope="session", autouse=True)
def noise_cache(tmp_path_factory) -> Path:
    """Tests build their tiny noise tables in a private cache, never in the user's."""
    path = tmp_path_factory.mktemp("noise-cache")
    os.environ["ES_ATARI_CACHE"] = str(path)
    return path


def make_config(*overrides: str) -> DictConfig:
    import es_atari.__main__  # noqa: F401  (registers the schema and the slug resolver)

    with initialize_config_dir(version_base="1.3", config_dir=str(CONF)):
        return compose(config_name="config", overrides=list(overrides))


def python_m(*args: str, timeout: float = 300, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    """`python -m <args>` from the repository root, its output captured as text."""
    return subprocess.run(
        [sys.executable, "-m", *args], capture_output=True, text=True, cwd=cwd, timeout=timeout
    )


def pool_worker_pids(driver_pid: int) -> list[int]:
    """The pids of a driver's pool workers: the children of its fork server
    (es_atari/backends/pool.py), oldest first."""
    import psutil

    workers = []
    for child in psutil.Process(driver_pid).children(recursive=True):
        try:
            if "forkserver" in " ".join(child.parent().cmdline()):
                workers.append(child)
        except (psutil.NoSuchProcess, AttributeError):  # gone meanwhile
            continue
    return [p.pid for p in sorted(workers, key=lambda p: p.create_time())]
