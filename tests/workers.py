"""Small workers for the backend tests, in a module that imports little: every worker process a
test starts (and every replacement) imports it."""

from __future__ import annotations

import functools
import os
import signal
import time
from collections.abc import Callable


class Counter:
    """A worker with state: broadcasts of `add` change it, tasks answer with it. A task
    ("die", marker) kills its process the first time it is played (the marker says so)."""

    def __init__(self, total: int = 0) -> None:
        self.total = total

    def add(self, x: int, die_once: str = "") -> int:
        if die_once:
            _die_once(die_once)
        self.total += x
        return self.total

    def part(self, die_once: str, part: int, parts: int, machine: str) -> tuple[int, int, str]:
        """A split's answer: which part of how many, on which machine; its state unchanged."""
        if die_once:
            _die_once(die_once)
        return part, parts, machine

    def checkpoint(self, total: int) -> None:
        """Nothing to write; `restart` below makes replacements start at `total`."""

    def run(self, task: tuple[str, object]) -> tuple[int, tuple[str, object]]:
        kind, arg = task
        if kind == "die":
            _die_once(str(arg))
        time.sleep(0.05)
        return self.total, task


def _die_once(marker: str) -> None:
    """Die if this process is the first to create `marker`: atomically, so that of two workers
    given the same broadcast at once exactly one dies (checking, then touching, let both)."""
    try:
        os.close(os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
    except FileExistsError:
        return
    os.kill(os.getpid(), signal.SIGKILL)


def restart(method: str, args: tuple) -> Callable[[], functools.partial] | None:
    """A restart point after call("checkpoint", total): replacements start at total."""
    if method != "checkpoint":
        return None
    return lambda: functools.partial(Counter, args[0])
