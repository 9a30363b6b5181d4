"""Stand-in workers for the Ray backend's tests (tests/test_ray_nodes.py), in a module that
imports little: every actor those tests start imports it. It holds no tests."""

from __future__ import annotations

import os
import time


class Parts:
    """A worker with state (`add` broadcasts change it), whose tasks and split parts say where
    they ran."""

    def __init__(self, total: int = 0) -> None:
        self.total = total

    def add(self, x: int) -> int:
        self.total += x
        return self.total

    def run(self, task: int) -> tuple[int, int]:
        time.sleep(0.01 * (task % 3))  # uneven tasks, as episodes are
        return task, task * task + self.total

    def part(self, tag: str, part: int, parts: int, machine: str) -> tuple:
        import ray

        here = ray.get_runtime_context().get_node_id()
        return tag, part, parts, machine, here, os.getpid()
