"""What runs in the process of one Ray actor of es_atari/core/backends/ray.py.

`Shell` holds one worker built by the factory and answers the driver's calls: `run_chunk`, a
range of tasks, and `call`, a method of the worker. Its worker is a replica (one per actor:
`backend.replicas_per_actor: 1`), or a `NodePool` of k replicas in k processes on the actor's
node (`replicas_per_actor: k`). With a node pool a machine's tasks cross the network once a
generation, as one range and one message of results, and are dealt to the node's cores by the
pool, one at a time to whichever replica is free: the dealer per machine of docs/scaling.md.
Everything below the actor is the process pool's (es_atari/core/backends/pool.py): its
deadline, its replacements and their replay, its shared gradient; the driver sees one worker.
"""

from __future__ import annotations

import functools
import logging
import os
import pickle
import signal
from collections.abc import Callable, Sequence
from typing import Any

import ray

from es_atari.core.backends import WorkerError, close_worker, remote_method
from es_atari.core.backends.recovery import Deadline, Restart
from es_atari.core.threads import pin_threads


def dumps(obj: object) -> bytes:
    return pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)


class Shell:
    """One worker built by the factory, in an actor's process."""

    def __init__(self, factory: Callable[[], Any]) -> None:
        signal.signal(signal.SIGUSR2, signal.SIG_IGN)  # Slurm's warning is for the driver
        pin_threads()
        # A worker that cannot be built here (a run directory this node does not share, a
        # package missing) is said by `where` in one line: Ray would report the actor dead,
        # its cause only in the node's own logs.
        self.failed = ""
        try:
            self.worker = factory()
        except Exception as e:
            self.worker, self.failed = None, " ".join(f"{type(e).__name__}: {e}".split())[:400]

    def where(self) -> tuple[str, str, int, str]:
        """(node id, ip, pid, why its worker could not be built or "")."""
        context = ray.get_runtime_context()
        return context.get_node_id(), ray.util.get_node_ip_address(), os.getpid(), self.failed

    def run_chunk(self, tasks: bytes) -> bytes:
        """(the results in task order, the worker's own failures since the last chunk, and
        what it said of them: the driver's terminal shows it)."""
        batch = pickle.loads(tasks)
        if isinstance(self.worker, NodePool):
            return dumps(self.worker.run_many(batch))
        return dumps(([self.worker.run(task) for task in batch], 0, []))

    def call(self, message: bytes, *extra: Any) -> bytes:
        method, *args = pickle.loads(message)
        return dumps(remote_method(self.worker, method)(*args, *extra))

    def close(self) -> None:
        close_worker(self.worker)


class NodePool:
    """k replicas in a process pool on this node, as one worker: a method the driver
    broadcasts goes to every replica and their one answer comes back (they must agree); the
    split is the pool's own (its replicas share the gradient); a call goes to replica 0."""

    def __init__(
        self,
        factory: Callable[[], Any],
        replicas: int,
        max_failures: int,
        restart: Restart | None,
        deadline: Deadline,
    ) -> None:
        from es_atari.core.backends.pool import PoolBackend

        self.machine = f"ray-node-pool-{os.getpid()}"  # this pool's shared gradient, no other's
        self.said = _Said()  # the pool's lines on its failures, for the driver to show
        logging.getLogger("es_atari").addHandler(self.said)
        self.pool = PoolBackend(factory, replicas, max_failures, restart, deadline, self.machine)

    def run_many(self, tasks: Sequence[Any]) -> tuple[list[Any], int, list[str]]:
        """The tasks' results, and this pool's failures since its last range with their lines:
        its budget (max_failures) runs from one range to the next, and a death during a split
        or a broadcast is counted with the next generation's range."""
        results = self.pool.map(tasks)
        lines, self.said.lines = self.said.lines, []
        return results, self.pool.failures(), lines

    def share_gradient(self, *args: Any) -> list[str]:
        """The driver's split names this actor's place on its node; the pool's replicas divide
        the gradient between them whatever it says. Their reasons for not sharing in memory."""
        answers = self.pool.split("share_gradient", *args[:-3])
        return [reason for answer in answers for reason in (answer or [])]

    def call_first(self, method: str, *args: Any) -> Any:
        """Replica 0's answer (a checkpoint: the pool's replacements start from it next)."""
        return self.pool.call(method, *args)

    def restart_from(self, method: str, *args: Any) -> None:
        """Another actor's replica 0 answered call(method, *args): the restart point moves
        for this pool's replacements too (a checkpoint: their replay starts from it)."""
        self.pool.restart_from(method, args)

    def close(self) -> None:
        self.pool.close()

    def __getattr__(self, method: str) -> Callable[..., Any]:
        if method.startswith("_") or method in ("pool", "machine", "said"):
            raise AttributeError(method)

        def broadcast(*args: Any) -> Any:
            answers = self.pool.broadcast(method, *args)
            if any(dumps(a) != dumps(answers[0]) for a in answers[1:]):
                raise WorkerError(f"the replicas of {self.machine} disagree after {method}")
            return answers[0]

        return broadcast


class _Said(logging.Handler):
    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.lines: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.lines.append(record.getMessage())


def node_factory(
    factory: Callable[[], Any],
    replicas: int,
    max_failures: int,
    restart: Restart | None,
    deadline: Deadline,
) -> Callable[[], NodePool]:
    """A picklable factory of a NodePool of `replicas` replicas built by `factory`."""
    return functools.partial(NodePool, factory, replicas, max_failures, restart, deadline)


def pooled(
    factory: Callable[[], Any],
    restart: Restart | None,
    k: int,
    budget: int,
    deadline: Deadline | None,
) -> tuple[Callable[[], Any], Restart | None]:
    """The factory and restart point of actors that each hold a pool of k replicas."""

    def pooled_restart(
        method: str, args: tuple[Any, ...]
    ) -> Callable[[], Callable[[], Any]] | None:
        point = restart(method, args) if restart else None
        if point is None:
            return None
        return lambda: node_factory(point(), k, budget, restart, deadline or Deadline())

    return node_factory(factory, k, budget, restart, deadline or Deadline()), pooled_restart
