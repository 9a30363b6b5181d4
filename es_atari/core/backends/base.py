"""What every backend is and raises, and what a worker answers to: the names the driver calls
(`Backend.broadcast("tell", ...)`, `call("save_checkpoint", ...)`) are `RemoteReplica`'s
methods. Imports nothing else of the package, so the checkpoints, the run directory and the
loop may all import it."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Any, Protocol


class WorkerError(RuntimeError):
    """A worker raised, or its process died. The message is one line; `details` has the
    worker's traceback where there is one."""

    def __init__(self, message: str, details: str = "") -> None:
        super().__init__(message)
        self.details = details


class CapacityError(WorkerError):
    """The workers asked for do not fit what the machines offer: a setting to change, not a
    failure to recover from or a run to continue."""


class NodeRefused(CapacityError):
    """A node cannot run the workers as it is set up (another version, a directory it does not
    share, a cache it cannot write): the node to fix, named in the message."""


class WorkerDied(WorkerError):
    """The worker's process (or its node) is gone; a replacement may take its place."""


class StoppedAtStart(Exception):
    """A stop (Ctrl-C, SIGTERM) came while the backend waited to start (joining a cluster):
    the training loop ends the run as interrupted, at once."""

    def __init__(self, signum: int, what: str) -> None:
        super().__init__(what)
        self.signum, self.what = signum, what


# first_to_finish (es_atari/core/batches.py): told each result as it comes (task index, result;
# None for a task cut short), it says whether the batch is full; once it is, a backend deals no
# more of the map's tasks and cuts those still playing, and their results are None.
Full = Callable[[int, Any], bool]


class Backend(Protocol):
    @property
    def workers(self) -> int: ...  # read only: ray's is a property (its live actors)
    def map(self, tasks: Sequence[Any], full: Full | None = None) -> list[Any]: ...
    def broadcast(self, method: str, *args: Any) -> list[Any]: ...
    def split(self, method: str, *args: Any) -> list[Any]: ...
    def split_then_broadcast(
        self, split: str, split_args: tuple[Any, ...], method: str, args: tuple[Any, ...]
    ) -> tuple[list[Any], list[Any], float]: ...  # both's answers, and the split's seconds
    def call(self, method: str, *args: Any) -> Any: ...
    def traffic_bytes(self) -> list[int]: ...
    def failures(self) -> int: ...
    def close(self) -> None: ...


class RemoteReplica(Protocol):
    """A training worker, as the driver calls it by name through any backend
    (es_atari/core/replica.py's ReplicaCore and the kinds' replicas implement it)."""

    def run(self, task: Any) -> Any: ...  # one task's result (core/generation.py Result)
    def theta_sha256(self) -> str: ...
    def share_gradient(
        self, generation: int, indices: Any, returns: Any, part: int, parts: int, machine: str
    ) -> list[str]: ...  # why it could not share through memory, [] when it did
    def tell(self, generation: int, indices: Any, returns: Any, shared: Any = None) -> Any: ...
    def save_checkpoint(self, path: str) -> str: ...
    def save_theta(self, path: str) -> None: ...
    def close(self) -> None: ...


class _Rounds(Protocol):
    def split(self, method: str, *args: Any) -> list[Any]: ...
    def broadcast(self, method: str, *args: Any) -> list[Any]: ...


def in_two_rounds(
    backend: _Rounds, split: str, split_args: tuple[Any, ...], method: str, args: tuple[Any, ...]
) -> tuple[list[Any], list[Any], float]:
    """`split(split, *split_args)`'s round, then `broadcast(method, *args)`'s: their answers,
    and the seconds the split took (Backend.split_then_broadcast, where no transport does
    both in one call)."""
    started = time.perf_counter()
    parts = backend.split(split, *split_args)
    split_s = time.perf_counter() - started
    return parts, backend.broadcast(method, *args), split_s
