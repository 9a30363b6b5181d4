"""What runs in the process of one Ray actor of es_atari/core/backends/ray.py.

`Shell` holds one worker built by the factory and answers the driver's calls: `run_chunk`, a
range of tasks, and `call`, a method of the worker. Its worker is a replica (one per actor:
`backend.replicas_per_actor: 1`), or a `NodePool` of k replicas in k processes on the actor's
node (`replicas_per_actor: k`). A node pool is fed a generation's tasks on demand, range after
range of at least k tasks, each call bringing a range and answering the one before
(`NodePool.feed`); a thread of the actor deals the pool's tasks one at a time to whichever
replica is free, from every range the pool holds, so that no replica waits for a range's tail
and no node waits for another's: the driver deals the ranges to whichever pool asks.
Everything below the actor is the process pool's (es_atari/core/backends/pool.py): its
deadline, its replacements and their replay, its shared gradient; the driver sees one worker.
"""

from __future__ import annotations

import functools
import logging
import os
import pickle
import signal
import threading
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
        self.closed = -1  # the newest generation whose batch is full (first_to_finish)
        try:
            self.worker = factory()
        except Exception as e:
            self.worker, self.failed = None, " ".join(f"{type(e).__name__}: {e}".split())[:400]

    def where(self) -> tuple[str, str, int, str]:
        """(node id, ip, pid, why its worker could not be built or "")."""
        context = ray.get_runtime_context()
        return context.get_node_id(), ray.util.get_node_ip_address(), os.getpid(), self.failed

    def run_first(self, tasks: bytes) -> bytes:
        """first_to_finish: a node pool's `feed_first` ((index, result) pairs as they end);
        a single replica plays its one (index, task) pair, unless its generation is closed."""
        batch = pickle.loads(tasks)
        if isinstance(self.worker, NodePool):
            return dumps(self.worker.feed_first(batch))
        closed = self.closed
        played = [(i, None if t.generation <= closed else self.worker.run(t)) for i, t in batch]
        return dumps((played, 0, []))

    def run_chunk(self, tasks: bytes) -> bytes:
        """(the results in task order, the worker's own failures since the last chunk, and
        what it said of them: the driver's terminal shows it). A node pool's answer is for the
        range it was sent before this one (`NodePool.feed`)."""
        batch = pickle.loads(tasks)
        if isinstance(self.worker, NodePool):
            return dumps(self.worker.feed(batch))
        return dumps(([self.worker.run(t) for t in batch], 0, []))

    @ray.method(concurrency_group="control")
    def close_generation(self, generation: int) -> None:
        """first_to_finish: `generation`'s batch is full. In a thread of its own, beside the
        call that plays: a node pool cuts its replicas' episodes (pool.close_generation); a
        single replica plays none of the generation's tasks it has not started."""
        self.closed = max(self.closed, generation)
        if isinstance(self.worker, NodePool):
            self.worker.pool.close_generation(generation)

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
        self._stream: _Stream | None = None  # while a generation's ranges are being played
        self._last: _Range | None = None  # the range the previous `feed` brought

    def feed(self, tasks: Sequence[Any]) -> tuple[list[Any] | None, int, list[str]]:
        """Pipelined: queue `tasks` (a range; none at the generation's end) behind the ranges
        fed before it, and answer the range the previous feed brought once it is played (None:
        it brought none). The pool's replicas take tasks one at a time from every range it
        holds, so the next range starts on each replica as it frees, never after the last
        task of the one before. With the results: this pool's failures since its last answer
        and their lines (its budget, max_failures, runs from one answer to the next; a death
        during a split or a broadcast is counted with the next generation's)."""
        previous, self._last = self._last, _Range(len(tasks)) if tasks else None
        if self._last is not None:
            if self._stream is None:
                self._stream = _Stream(self.pool)
            self._stream.put(self._last, tasks)
        results = None if previous is None or self._stream is None else self._stream.wait(previous)
        if self._last is None and self._stream is not None and self._stream.idle():
            self._stream.close()  # the generation's end: the pool is free for the tell
            self._stream = None
        lines, self.said.lines = self.said.lines, []
        return results, self.pool.failures(), lines

    def feed_first(self, tasks: Sequence[tuple[int, Any]]) -> tuple[list, int, list[str]]:
        """first_to_finish (es_atari/core/backends/ray_first.py): queue these (index, task)
        pairs, and answer, as soon as one is played, every (index, result) played since the
        last answer ([] once the pool holds none): the driver counts results as they end, not
        a range at a time. With the pool's failures and lines, as `feed`'s."""
        if tasks:
            if self._stream is None:
                self._stream = _Stream(self.pool)
            self._stream.put_first(tasks)
        played = self._stream.wait_first() if self._stream is not None else []
        if self._stream is not None and self._stream.idle():
            self._stream.close()  # nothing held: the pool is free for the tell
            self._stream = None
        lines, self.said.lines = self.said.lines, []
        return played, self.pool.failures(), lines

    def share_gradient(self, *args: Any) -> list[str]:
        """The driver's split names this actor's place on its node; the pool's replicas divide
        the gradient between them whatever it says. Their reasons for not sharing in memory."""
        answers = self.pool.split("share_gradient", *args[:-3])
        return [reason for answer in answers for reason in (answer or [])]

    def split_then_broadcast(
        self, split: str, split_args: tuple[Any, ...], method: str, args: tuple[Any, ...]
    ) -> tuple[list[str], Any]:
        """The split and the broadcast in one call from the driver (ray.py): the pool's
        replicas share the gradient, then each takes `method`; their reasons for not sharing,
        and their one answer."""
        reasons = self.share_gradient(*split_args, 0, 1, self.machine)
        return reasons, self._broadcast(method, *args)

    def call_first(self, method: str, *args: Any) -> Any:
        """Replica 0's answer (a checkpoint: the pool's replacements start from it next)."""
        return self.pool.call(method, *args)

    def restart_from(self, method: str, *args: Any) -> None:
        """Another actor's replica 0 answered call(method, *args): the restart point moves
        for this pool's replacements too (a checkpoint: their replay starts from it)."""
        self.pool.restart_from(method, args)

    def close(self) -> None:
        self.pool.close()

    def _broadcast(self, method: str, *args: Any) -> Any:
        answers = self.pool.broadcast(method, *args)
        if any(dumps(a) != dumps(answers[0]) for a in answers[1:]):
            raise WorkerError(f"the replicas of {self.machine} disagree after {method}")
        return answers[0]

    def __getattr__(self, method: str) -> Callable[..., Any]:
        """Any other method the driver names: broadcast to the replicas, their one answer."""
        if method.startswith("_") or method in ("pool", "machine", "said"):
            raise AttributeError(method)
        return functools.partial(self._broadcast, method)


class _Range:
    """A range of tasks fed to a node pool: its results as they come."""

    def __init__(self, size: int) -> None:
        self.results: list[Any] = [None] * size
        self.left = size


class _Stream:
    """The pool playing fed ranges in a thread of its own (`PoolBackend.stream`), while the
    actor's thread takes the driver's calls; an error of the pool (its failure budget spent)
    is raised in the actor's thread, at the next wait."""

    def __init__(self, pool: Any) -> None:
        from es_atari.core.backends.pool import Feed

        self._feed, self._done = Feed(), threading.Condition()
        self._open: set[_Range] = set()
        self._first_held = 0  # first_to_finish's tasks held (put_first), and those played
        self._first_played: list[tuple[int, Any]] = []
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._play, args=(pool,), daemon=True)
        self._thread.start()

    def _play(self, pool: Any) -> None:
        try:
            pool.stream(self._feed, self._record)
        except BaseException as e:
            with self._done:
                self._error = e
                self._done.notify_all()

    def _record(self, key: tuple[_Range | None, int], result: Any) -> None:
        with self._done:
            part, i = key
            if part is None:  # a first_to_finish task: answered as it ends
                self._first_held -= 1
                self._first_played.append((i, result))
                self._done.notify_all()
                return
            part.results[i] = result
            part.left -= 1
            if not part.left:
                self._done.notify_all()

    def put_first(self, tasks: Sequence[tuple[int, Any]]) -> None:
        with self._done:
            self._first_held += len(tasks)
        self._feed.put(((None, i), task) for i, task in tasks)

    def wait_first(self) -> list[tuple[int, Any]]:
        """Every (index, result) played since the last call, once there is one (or none is
        held); the pool's deadlines bound the wait, as `wait`'s."""
        with self._done:
            while not self._first_played and self._first_held and self._error is None:
                self._done.wait(timeout=_WAKE_S)
            if self._error is not None:
                raise self._error
            played, self._first_played = self._first_played, []
            return played

    def put(self, part: _Range, tasks: Sequence[Any]) -> None:
        with self._done:
            self._open.add(part)
        self._feed.put(((part, i), task) for i, task in enumerate(tasks))

    def wait(self, part: _Range) -> list[Any]:
        """`part`'s results once all are in. The pool's own deadlines bound the wait: a hung
        replica is killed and its task played again, and past the budget the pool raises."""
        with self._done:
            while part.left and self._error is None:
                self._done.wait(timeout=_WAKE_S)
            if self._error is not None:
                raise self._error
            self._open.discard(part)
            return part.results

    def idle(self) -> bool:
        with self._done:
            return not self._open and not self._first_held and not self._first_played

    def close(self) -> None:
        self._feed.end()
        self._thread.join()


_WAKE_S = 5.0  # a wait for a range looks at the pool's thread at least this often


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
