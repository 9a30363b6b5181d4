"""The shared noise table (the paper, §2.1: "a large block of Gaussian noise" that every worker
builds at start; the reference code's SharedNoiseTable, openai/evolution-strategies-starter
es_distributed/es.py: 250M float32 values from np.random.RandomState(123)).

Every perturbation is a contiguous slice ``table[i : i + dim]`` of one large block of standard
normal float32 values, drawn once from ``np.random.RandomState(seed).randn``: a member's whole
noise vector is named by one integer, which is what lets Algorithm 2 exchange scalars only.

The table lives in a file (``<cache_dir>/noise-<seed>-<size>.f32``), built once per machine and
memory-mapped read-only by every process. The operating system's page cache then holds a single
copy however many workers map it, it is never pickled or copied per worker, and later runs start
without rebuilding it. The paper-size table (250M values) is 1 GB.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path

import numpy as np

BUILD_CHUNK = 8_000_000  # values per RandomState.randn call while building (bounded memory)


def table_path(cache_dir: str | os.PathLike[str], size: int, seed: int) -> Path:
    return Path(cache_dir).expanduser() / f"noise-{seed}-{size}.f32"


def build_values(size: int, seed: int, chunk: int = BUILD_CHUNK):
    """Yield the table in chunks; their concatenation is RandomState(seed).randn(size) as float32.

    RandomState keeps its Gaussian state between calls, so chunked draws are the same stream as
    one big draw (a test checks this), without a 2 GB float64 temporary for the paper's table.
    """
    rng = np.random.RandomState(seed)
    done = 0
    while done < size:
        n = min(chunk, size - done)
        yield rng.randn(n).astype(np.float32)
        done += n


def ensure_table(cache_dir: str | os.PathLike[str], size: int, seed: int) -> Path:
    """Build the table file unless it exists; safe when several processes race to build it."""
    path = table_path(cache_dir, size, seed)
    if path.exists() and path.stat().st_size == size * 4:
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_suffix(".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # a second builder waits, then finds the file done
        if path.exists() and path.stat().st_size == size * 4:
            return path
        tmp = path.with_suffix(f".tmp{os.getpid()}")
        try:
            with open(tmp, "wb") as f:
                for values in build_values(size, seed):
                    f.write(values.tobytes())
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)  # atomic: no reader ever sees a half-written table
        finally:
            with contextlib.suppress(FileNotFoundError):
                tmp.unlink()
    return path


class NoiseTable:
    """A read-only view of the table; ``get`` returns slices without copying."""

    def __init__(self, values: np.ndarray) -> None:
        if values.dtype != np.float32 or values.ndim != 1:
            raise ValueError("noise table must be a 1-D float32 array")
        self.values = values

    @classmethod
    def open(cls, cache_dir: str | os.PathLike[str], size: int, seed: int) -> NoiseTable:
        path = ensure_table(cache_dir, size, seed)
        return cls(np.memmap(path, dtype=np.float32, mode="r", shape=(size,)))

    @property
    def size(self) -> int:
        return int(self.values.shape[0])

    def get(self, index: int, dim: int) -> np.ndarray:
        return self.values[index : index + dim]
