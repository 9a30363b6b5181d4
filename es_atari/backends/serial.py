"""One replica in this process: the reference backend the others must match bit for bit."""

from __future__ import annotations

import numpy as np

from es_atari.replica import Replica, ReplicaSpec, Result, Task
from es_atari.strategy import TellInfo


class SerialBackend:
    def __init__(self, spec: ReplicaSpec) -> None:
        self.replica = Replica(spec)
        self.workers = 1
        self.initial_sha256 = [self.replica.theta_sha256]

    def evaluate(self, tasks: list[Task]) -> list[Result]:
        return [self.replica.run(task) for task in tasks]

    def tell(self, generation: int, returns: np.ndarray) -> list[TellInfo]:
        return [self.replica.tell(generation, returns)]

    def save_checkpoint(self, path: str) -> str:
        return self.replica.save_checkpoint(path)

    def save_theta(self, path: str) -> None:
        self.replica.save_theta(path)

    def traffic_bytes(self) -> list[int]:
        return [0]  # nothing crosses a process boundary

    def close(self) -> None:
        self.replica.env.close()
