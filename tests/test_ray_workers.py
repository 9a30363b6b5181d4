"""Stand-in workers for the Ray backend's tests (tests/test_ray_nodes.py), in a module that
imports little: every actor those tests start imports it. It holds no tests."""

from __future__ import annotations

import os
import time
from dataclasses import dataclass


class Parts:
    """A worker with state (`add` broadcasts change it), whose tasks and split parts say where
    they ran."""

    def __init__(self, total: int = 0, slow_start: str = "") -> None:
        if slow_start and os.path.exists(slow_start):  # a replacement that takes a while
            time.sleep(8.0)
        self.total = total

    def add(self, x: int) -> int:
        self.total += x
        return self.total

    def run(self, task: int | str) -> tuple[int | str, int]:
        if isinstance(task, str):  # a path: the first actor to create it dies
            try:
                os.close(os.open(task, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            except FileExistsError:
                return task, self.total
            os._exit(1)
        time.sleep(0.01 * (task % 3))  # uneven tasks, as episodes are
        return task, task * task + self.total

    def part(self, tag: str, part: int, parts: int, machine: str) -> tuple:
        import ray

        here = ray.get_runtime_context().get_node_id()
        return tag, part, parts, machine, here, os.getpid()

    def hang(self, path: str) -> int:
        """The first actor to create `path` stops answering (alive, silent: a hung tell)."""
        if path:
            try:
                os.close(os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
                time.sleep(3600)
            except FileExistsError:
                pass
        return self.total


class Blocker:
    """An actor that only holds a CPU, so that a replacement finds none."""

    def ready(self) -> bool:
        return True


@dataclass(frozen=True)
class Play:
    """A stand-in episode: a task of `generation` that takes `seconds`."""

    generation: int
    seconds: float
    mark: str = ""  # a file the task's pid is appended to as it starts


class Episodes:
    """A worker whose tasks last their `seconds` in Python (a first_to_finish map cuts them
    short: es_atari/core/backends/pool_process.py Cutter)."""

    def run(self, task: Play) -> tuple[int, float, int]:
        if task.mark:
            with open(task.mark, "a") as f:
                f.write(f"{os.getpid()}\n")
        end = time.monotonic() + task.seconds
        while time.monotonic() < end:
            time.sleep(0.005)
        return task.generation, task.seconds, os.getpid()


class Converting(Episodes):
    """An episode whose code turns any exception into another (`raise`), or swallows it
    (`swallow`): what a cut may land in (a generator makes StopIteration a RuntimeError)."""

    def __init__(self, mode: str) -> None:
        self.mode = mode

    def run(self, task: Play) -> tuple[int, float, int]:
        try:
            return super().run(task)
        except BaseException as e:
            if self.mode == "swallow":
                return task.generation, -1.0, os.getpid()
            raise RuntimeError("generator raised StopIteration") from e


class Compiling(Episodes):
    """An episode that marks its start and first holds numba's compiler lock for a second, as
    a kernel compiled or loaded on first use does ("released" is marked once it lets go)."""

    def __init__(self) -> None:
        from numba.core.compiler_lock import global_compiler_lock  # imported before any task

        self.lock = global_compiler_lock

    def run(self, task: Play) -> tuple[int, float, int]:
        if task.mark:
            with open(task.mark, "a") as f:
                f.write("locked\n")
            with self.lock:
                end = time.monotonic() + 1.0
                while time.monotonic() < end:
                    time.sleep(0.005)
            with open(task.mark, "a") as f:
                f.write("released\n")
        return super().run(task)
