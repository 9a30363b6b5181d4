"""Transports between the driver and the replicas. They move scalars, never parameters.

Every backend offers the same four calls:

    evaluate(tasks)          -> results, one per task (any order; the caller sorts)
    tell(generation, returns) -> one TellInfo per replica (each applied the update itself)
    save_checkpoint(path)     replica 0 writes its ES state; returns the file's sha256
    save_theta(path)          replica 0 writes its theta (at the end of a run)
    close()

`serial` runs one replica in this process; `pool` runs one replica per worker process.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from es_atari.replica import ReplicaSpec, Result, Task
from es_atari.strategy import TellInfo


class Backend(Protocol):
    workers: int
    initial_sha256: list[str]

    def evaluate(self, tasks: list[Task]) -> list[Result]: ...
    def tell(self, generation: int, returns: np.ndarray) -> list[TellInfo]: ...
    def save_checkpoint(self, path: str) -> str: ...
    def save_theta(self, path: str) -> None: ...
    def traffic_bytes(self) -> list[int]: ...
    def close(self) -> None: ...


def make_backend(name: str, spec: ReplicaSpec, workers: int) -> Backend:
    if name == "serial":
        from es_atari.backends.serial import SerialBackend

        return SerialBackend(spec)
    if name == "pool":
        from es_atari.backends.pool import PoolBackend

        return PoolBackend(spec, workers)
    raise ValueError(f"backend={name!r}; valid: serial, pool")
