"""Pools of workers that play episodes. They move tasks and scalars, never parameters.

Every pool of episodes in the project (training, the Table 2 evaluation, the benchmark, the
experiments) uses one interface. A backend is built from a `factory`, a picklable callable that
builds one worker object in whatever process the backend puts it (a Replica for training); the
worker's `run(task)` plays one task. Then:

    map(tasks)                 -> one result per task, in task order; tasks are dealt one at a
                                  time to whichever worker is free, so a worker with short
                                  episodes takes more of them
    broadcast(method, *args)   -> every worker's answer to worker.method(*args), in worker order
                                  (Algorithm 2's tell: each replica applies the update itself)
    call(method, *args)        -> worker 0's answer (it writes a checkpoint, or the final theta)
    traffic_bytes()            -> bytes each worker sent and received since the last call
    close()

`serial` runs one worker in this process (the reference every other backend matches bit for
bit); `pool` runs one worker per process on this machine.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol

BACKENDS = ("serial", "pool")


class WorkerError(RuntimeError):
    """A worker raised, or its process died. The message is one line; `details` has the
    worker's traceback where there is one."""

    def __init__(self, message: str, details: str = "") -> None:
        super().__init__(message)
        self.details = details


class Backend(Protocol):
    workers: int

    def map(self, tasks: Sequence[Any]) -> list[Any]: ...
    def broadcast(self, method: str, *args: Any) -> list[Any]: ...
    def call(self, method: str, *args: Any) -> Any: ...
    def traffic_bytes(self) -> list[int]: ...
    def close(self) -> None: ...


def make_backend(name: str, factory: Callable[[], Any], workers: int) -> Backend:
    if name == "serial":
        from es_atari.backends.serial import SerialBackend

        return SerialBackend(factory)
    if name == "pool":
        from es_atari.backends.pool import PoolBackend

        return PoolBackend(factory, workers)
    raise ValueError(f"backend={name!r}; valid: {', '.join(BACKENDS)}")


def remote_method(worker: object, method: str) -> Callable[..., Any]:
    """`worker.method`, if it is a public method; a message naming anything else is an error
    (a misspelt method must not be silently ignored while the driver waits for an answer)."""
    found = getattr(worker, method, None) if not method.startswith("_") else None
    if not callable(found):
        raise AttributeError(f"{type(worker).__name__} has no method {method!r}")
    return found
