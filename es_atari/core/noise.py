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

Beside it, ``noise-<seed>-<size>.sha256`` holds the sha256 of the values as they were drawn
(computed while building, not read back from the file). `verify_table` hashes the file against
it before training, on the driver's machine and on every node of a cluster, and against the
driver's checksum: a file damaged or overwritten (same size, other bytes), or a node whose table
differs from the driver's, is refused in one line before any episode is played. Replicas only
memory-map the file (`NoiseTable.open`), so the 1 GB is hashed once per node and run, not once
per worker (what that costs: docs/performance.md, "Costs the design rests on").
"""

from __future__ import annotations

import fcntl
import hashlib
import os
import socket
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

import numpy as np

from es_atari.core import atomic

BUILD_CHUNK = 8_000_000  # values per RandomState.randn call while building (bounded memory)
HASH_CHUNK = 1 << 23  # bytes read at a time while hashing the file


class NoiseTableError(RuntimeError):
    """The table file is damaged, or is not the driver's table; the message is one line."""


def table_path(cache_dir: str | os.PathLike[str], size: int, seed: int) -> Path:
    return Path(cache_dir).expanduser() / f"noise-{seed}-{size}.f32"


def checksum_path(cache_dir: str | os.PathLike[str], size: int, seed: int) -> Path:
    return table_path(cache_dir, size, seed).with_suffix(".sha256")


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


def _write_atomic(path: Path, write: Callable[[BinaryIO], object]) -> None:
    with atomic.replaced(path) as tmp, open(tmp, "wb") as f:
        write(f)


def _ready(path: Path, size: int) -> bool:
    sums = path.with_suffix(".sha256")
    return path.exists() and path.stat().st_size == size * 4 and sums.exists()


def ensure_table(cache_dir: str | os.PathLike[str], size: int, seed: int) -> Path:
    """Build the table file and its checksum unless they exist; safe when several processes
    race to build them. A table built before checksums were kept gets its checksum from the
    values drawn again (not from the file, which may be the damaged thing)."""
    path = table_path(cache_dir, size, seed)
    if _ready(path, size):
        return path
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path.with_suffix(".lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)  # a second builder waits, then finds the file done
        if _ready(path, size):
            return path
        digest = hashlib.sha256()
        build = not (path.exists() and path.stat().st_size == size * 4)

        def write_table(f: BinaryIO) -> None:
            for values in build_values(size, seed):
                data = values.tobytes()
                digest.update(data)
                f.write(data)

        if build:
            _write_atomic(path, write_table)
        else:
            for values in build_values(size, seed):
                digest.update(values.tobytes())
        sums = path.with_suffix(".sha256")
        _write_atomic(sums, lambda f: f.write(f"{digest.hexdigest()}\n".encode()))
    return path


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(HASH_CHUNK):
            digest.update(block)
    return digest.hexdigest()


def verify_table(
    cache_dir: str | os.PathLike[str], size: int, seed: int, expected: str | None = None
) -> str:
    """Build or find the table; check the file against its checksum and, if given, against
    `expected` (the driver's). Returns the checksum; raises NoiseTableError."""
    path = ensure_table(cache_dir, size, seed)
    recorded = checksum_path(cache_dir, size, seed).read_text().strip()
    found = file_sha256(path)
    host = socket.gethostname()
    if found != recorded:
        raise NoiseTableError(
            f"noise table {path} on {host} is damaged: its sha256 is {found[:16]}..., the values "
            f"drawn had {recorded[:16]}...; delete it and its .sha256 to have it rebuilt"
        )
    if expected is not None and recorded != expected:
        raise NoiseTableError(
            f"noise table {path} on {host} differs from the driver's (sha256 {recorded[:16]}..., "
            f"the driver's {expected[:16]}...); every node must draw the same table"
        )
    return recorded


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
