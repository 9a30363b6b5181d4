"""The update's gradient, computed once per machine and divided among its workers.

Algorithm 2 (Salimans et al. 2017, §2.1) has every worker apply the update itself from the
broadcast returns, so nothing but scalars crosses a machine. Its costly part is the weighted sum
of one noise slice per pair (strategy.weighted_noise_sum): at population 5,000 and a million
parameters, 2,500 slices of 4 MB read per update. Every worker of a machine would compute the
same sum; here the machine's workers compute it once between them:

    split("share_gradient", ...)   worker `part` of the machine's `parts` computes its range of
                                   the gradient's entries into one file the machine shares
    broadcast("tell", ...)         every worker reads the whole gradient from that file and takes
                                   its own Adam step (O(dim)) on its own theta

Each entry of the gradient is a sum over the pairs in index order whatever range it falls in, so
the shared gradient is bit for bit the one a worker computes alone (strategy.py).

A reader never trusts the file's contents, only a digest: each part's record holds the blake2b
of (the generation's tag, the part's place, its values) as the writer computed them, and a
reader hashes what it copied under the tag it expects. Whatever the memory ordering between
processes, a part half written, left from another generation, or written by another run gives
another digest, and the reader then computes the gradient itself (a replacement replaying old
generations does so too): sharing can make an update slower, never different.

The file is <dir>/es-atari-<key>.grad in /dev/shm (memory, where there is one), named by the run
directory, the machine and the dimension; it holds MAX_PARTS records and then dim float32.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import mmap
import os
import struct
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

log = logging.getLogger("es_atari")

MAX_PARTS = 1024  # workers of one machine sharing a gradient (more: the last ones share none)
ALIGN = 16  # float32 values: a part starts on a 64-byte cache line, so parts never share one
RECORD = struct.Struct("<32sqq32s")  # tag, parts, part, digest
HEADER = MAX_PARTS * RECORD.size


def shared_dir() -> Path:
    """/dev/shm where it exists (memory, never written to disk), else the temporary directory."""
    return SHM if SHM.is_dir() and os.access(SHM, os.W_OK) else Path(tempfile.gettempdir())


SHM = Path("/dev/shm")


def fallback_reason(path: Path, error: OSError) -> str:
    """Why a worker could not map its machine's gradient file, in one line."""
    why = error.strerror or str(error)
    return f"{path.parent} refused the shared gradient ({why}): each worker computes it whole"


def off_memory(path: Path) -> list[str]:
    """[why] where /dev/shm exists but the file is elsewhere (it is unwritable); else []."""
    if path.parent == SHM or not SHM.is_dir():
        return []
    return [f"{SHM} is not writable: the shared gradient is on disk, in {path.parent}"]


class Fallbacks:
    """The driver's account of the splits: how many workers could not share through memory
    this generation (progress.csv's shared_fallbacks), each reason said once in a line."""

    def __init__(self) -> None:
        self.said: set[str] = set()

    def count(self, answers: list[Any]) -> int:
        reasons = [r for answer in answers for r in (answer or [])]
        for reason in dict.fromkeys(reasons):
            if reason not in self.said:
                self.said.add(reason)
                log.warning("the gradient is not shared in memory: %s", reason)
        return len(reasons)


def segment_path(run_dir: str, machine: str, dim: int) -> Path:
    name = f"{Path(run_dir).resolve()}\0{machine}\0{dim}"
    return shared_dir() / f"es-atari-{hashlib.sha256(name.encode()).hexdigest()[:24]}.grad"


def tag_of(generation: int, indices: np.ndarray, returns: np.ndarray) -> bytes:
    """What names one generation's gradient: its number, noise indices and returns."""
    h = hashlib.sha256(struct.pack("<q", generation))
    h.update(np.ascontiguousarray(indices, dtype=np.int64).tobytes())
    h.update(np.ascontiguousarray(returns, dtype=np.float64).tobytes())
    return h.digest()


def part_range(dim: int, part: int, parts: int) -> tuple[int, int]:
    """Entries [lo, hi) of part `part` of `parts`: equal shares, starting on a cache line."""

    def edge(j: int) -> int:
        return dim if j == parts else (dim * j // parts) // ALIGN * ALIGN

    return edge(part), edge(part + 1)


def _digest(tag: bytes, part: int, parts: int, values: np.ndarray) -> bytes:
    h = hashlib.blake2b(tag + struct.pack("<qq", part, parts), digest_size=32)
    h.update(np.ascontiguousarray(values).data.cast("B"))
    return h.digest()


class SharedGradient:
    """One machine's gradient file, mapped by each of its workers."""

    def __init__(self, path: Path, dim: int) -> None:
        self.path, self.dim = path, dim
        size = HEADER + 4 * dim
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o600)
        try:
            # The space itself, not a sparse file: a full /dev/shm (a container's is often 64 MB)
            # is then an OSError here, for the caller to go on without sharing, rather than a
            # SIGBUS at the first write. Several workers may do this: all to the same size.
            if hasattr(os, "posix_fallocate"):
                os.posix_fallocate(fd, 0, size)
            elif os.fstat(fd).st_size < size:
                os.ftruncate(fd, size)
            self._map = mmap.mmap(fd, size)
        finally:
            os.close(fd)
        self.values = np.frombuffer(self._map, dtype=np.float32, count=dim, offset=HEADER)

    def write(
        self,
        tag: bytes,
        part: int,
        parts: int,
        compute: Callable[[int, int], np.ndarray],
    ) -> None:
        """Compute part `part` of `parts` (compute(lo, hi): entries lo..hi-1) into the file."""
        if parts > MAX_PARTS or not 0 <= part < parts:
            return  # beyond the records: this worker's readers compute the gradient themselves
        lo, hi = part_range(self.dim, part, parts)
        values = np.asarray(compute(lo, hi), dtype=np.float32)
        self._map[part * RECORD.size : (part + 1) * RECORD.size] = bytes(RECORD.size)
        self.values[lo:hi] = values
        record = RECORD.pack(tag, parts, part, _digest(tag, part, parts, values))
        self._map[part * RECORD.size : (part + 1) * RECORD.size] = record

    def read(self, tag: bytes) -> np.ndarray | None:
        """The whole gradient named `tag`, if every part of it is in the file and checks out."""
        records = [RECORD.unpack_from(self._map, 0)]
        parts = records[0][1]
        if records[0][0] != tag or not 1 <= parts <= MAX_PARTS:
            return None
        records += [RECORD.unpack_from(self._map, j * RECORD.size) for j in range(1, parts)]
        if any(r[0] != tag or r[1:3] != (parts, j) for j, r in enumerate(records)):
            return None
        values = self.values.copy()
        for j, record in enumerate(records):
            lo, hi = part_range(self.dim, j, parts)
            if _digest(tag, j, parts, values[lo:hi]) != record[3]:
                return None
        return values

    def close(self, unlink: bool = False) -> None:
        with contextlib.suppress(BufferError):  # a caller still holds a view: the OS frees it
            del self.values
            self._map.close()
        if unlink:
            with contextlib.suppress(FileNotFoundError):
                self.path.unlink()
