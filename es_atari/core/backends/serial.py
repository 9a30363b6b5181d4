"""One worker in this process: the reference backend the others must match bit for bit."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from es_atari.core.backends import close_worker, remote_method
from es_atari.core.backends.base import Full, in_two_rounds
from es_atari.core.threads import pin_threads

MACHINE = "serial"  # the name a split gives this process's machine


class SerialBackend:
    workers = 1

    def __init__(self, factory: Callable[[], Any]) -> None:
        pin_threads()  # the same thread counts as a pool worker: the same arithmetic
        self.worker = factory()

    def map(self, tasks: Sequence[Any], full: Full | None = None) -> list[Any]:
        results: list[Any] = [None] * len(tasks)
        for i, task in enumerate(tasks):
            results[i] = self.worker.run(task)
            if full is not None and full(i, results[i]):
                break  # first_to_finish: the rest never played (None)
        return results

    def broadcast(self, method: str, *args: Any) -> list[Any]:
        return [self.call(method, *args)]

    def split(self, method: str, *args: Any) -> list[Any]:
        return [self.call(method, *args, 0, 1, MACHINE)]  # one part: this process does it all

    def split_then_broadcast(
        self, split: str, split_args: tuple[Any, ...], method: str, args: tuple[Any, ...]
    ) -> tuple[list[Any], list[Any], float]:
        return in_two_rounds(self, split, split_args, method, args)

    def call(self, method: str, *args: Any) -> Any:
        return remote_method(self.worker, method)(*args)

    def traffic_bytes(self) -> list[int]:
        return [0]  # nothing crosses a process boundary

    def failures(self) -> int:
        return 0  # its one worker is this process: if it dies, so does the run

    def close(self) -> None:
        close_worker(self.worker)
