"""What the loop writes, timed on this machine's file system: a replica's checkpoint of each
workload's theta (for the cluster model's rounds, experiments/scaling_report.py) and, for the
emulated network's rows (experiments/scaling_network.py), a small kind's checkpoint and the
driver's files a generation."""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from es_atari.core import checkpoint, runlog, strategy
from experiments.scaling_workloads import ATARI_DIM, HUMANOID_DIM


def load() -> float:
    import os

    return os.getloadavg()[0]


def measure_checkpoint(dim: int, reps: int = 5) -> float:
    """A replica's checkpoint of a `dim`-parameter theta (checkpoint.save_replica_state: its
    theta and Adam moments, written, fsynced and hashed) in a temporary directory on the
    file system that holds the current directory: the median."""
    state = strategy.init_state(np.zeros(dim, dtype=np.float32))
    times = []
    with tempfile.TemporaryDirectory(dir=".") as tmp:
        for i in range(reps + 1):
            began = time.perf_counter()
            checkpoint.save_replica_state(Path(tmp) / f"{i}.npz", state, np.zeros(4))
            if i:
                times.append(time.perf_counter() - began)
    return statistics.median(times)


def measure_checkpoints() -> dict[str, Any]:
    return {
        "atari_paper": measure_checkpoint(ATARI_DIM),
        "humanoid": measure_checkpoint(HUMANOID_DIM),
        "started": time.strftime("%Y-%m-%d %H:%M:%S"),
        "load": load(),
    }


def file_costs(work: Path, n_params: int, reps: int = 15) -> dict[str, float]:
    """What the loop writes, timed here on the run directory's file system (medians): a
    replica's checkpoint (checkpoint.save_replica_state, fsynced and hashed) and the driver's
    files a generation (a progress.csv row appended, status.json and the checkpoint manifest
    replaced, each fsynced)."""
    state = strategy.init_state(np.zeros(n_params, dtype=np.float32))
    saves, files = [], []
    (work / "probe.csv").touch()
    for i in range(reps):
        began = time.perf_counter()
        checkpoint.save_replica_state(work / f"probe-{i}.npz", state, np.zeros(4))
        saves.append(time.perf_counter() - began)
        began = time.perf_counter()
        runlog.append_line(work / "probe.csv", "1," * 30 + "\n")
        runlog.write_json(work / "probe-status.json", {"generation": i, "state": "running"})
        runlog.write_json(work / "probe-manifest.json", {"config": {"k": "v" * 2000}})
        files.append(time.perf_counter() - began)
    return {"save_s": statistics.median(saves), "driver_files_s": statistics.median(files)}
