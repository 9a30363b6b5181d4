"""A process pool of workers (the paper's Algorithm 2 on one machine, when they are replicas).

Each worker process builds its own worker object from the factory (a Replica: theta from the
seed, the noise table memory-mapped, the VBN batch read from the run directory). Messages are
pickled by hand so their bytes can be counted: per generation a training worker exchanges a few
kilobytes, never a parameter vector. Workers are forked from CPython's "forkserver", a server
process that imported the heavy libraries once (`preload`) and did nothing else: a worker inherits
no torch, emulator or driver state, as a spawned one would, but starts without re-importing
torch, a cost that every worker and every replacement would pay again (its size:
docs/performance.md, "Costs the design rests on"). The server starts
with the first pool of a process and keeps that moment's environment variables for every
worker after it. One BLAS/OpenMP thread each.

The wire protocol, driver -> worker:
    ("run", task)              answered ("ok", worker.run(task))
    ("call", method, *args)    answered ("ok", worker.method(*args))
    ("stop",)                  the worker exits
Anything else is answered ("error", ...), as is any exception in the worker: the driver never
waits on a message the worker did not understand.

A worker process that dies (its pipe closes) is replaced as es_atari/core/backends/recovery.py says:
its task goes back to the front of the queue, a new process takes its slot, and while the new
one builds its worker and replays the broadcasts it missed (one message at a time, so neither
side can block on a full pipe) the other workers go on with the generation's tasks.
"""

from __future__ import annotations

import multiprocessing
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Sequence
from multiprocessing import get_context
from multiprocessing.connection import wait
from typing import Any

from es_atari.core.backends import WorkerDied
from es_atari.core.backends.base import Full
from es_atari.core.backends.pool_process import Worker
from es_atari.core.backends.recovery import READY, Deadline, Recovery, Replacing, Restart
from es_atari.core.threads import single_threaded_children

MACHINE = "pool"  # the name a split gives the one machine of the pool's workers
FEED_WAIT_S = 5.0  # a stream with nothing to play looks at its feed at least this often


def preload(factory: Callable[[], Any]) -> list[str]:
    """What the fork server imports before it forks any worker: numpy and the module that
    defines the factory's worker, with everything it imports (an Atari replica's: torch, the
    emulator; a MuJoCo replica's: no torch)."""
    target = getattr(factory, "func", factory)  # a functools.partial's function
    return ["numpy", getattr(target, "__module__", "numpy")]


class PoolBackend(Replacing):
    """`workers` processes of this machine, each building its worker from `factory`; a split
    names their machine `machine` (one name per pool where several share a machine)."""

    def __init__(
        self,
        factory: Callable[[], Any],
        workers: int | None,
        max_failures: int = 0,
        restart: Restart | None = None,
        deadline: Deadline | None = None,
        machine: str = MACHINE,
    ) -> None:
        self._deadline, self._machine = deadline or Deadline(), machine
        if workers is None or workers < 1:
            raise ValueError(f"workers={workers}; valid: an integer >= 1")
        single_threaded_children()
        # A child re-applies its parent's global start method; inside a joblib (loky) sweep job
        # that is "loky", which a plain child cannot set. Make it plain spawn.
        if multiprocessing.get_start_method(allow_none=True) not in (
            None,
            "spawn",
            "fork",
            "forkserver",
        ):
            multiprocessing.set_start_method("spawn", force=True)
        self._ctx = get_context("forkserver")
        self._ctx.set_forkserver_preload(preload(factory))  # once per process: a server stays
        self._recovery = Recovery(factory, max_failures, restart)
        # the newest generation whose batch is full (first_to_finish): its tasks are cut
        self.closed = self._ctx.RawValue("q", -1)
        self._workers = [Worker(i, self._ctx, factory, self.closed) for i in range(workers)]
        self.workers = workers
        try:
            for i in range(workers):
                self._join(i)  # built and ready
        except BaseException:
            self.close()
            raise

    # -- failures ---------------------------------------------------------------------------

    def _replace(self, slot: int, error: WorkerDied, lost_tasks: int) -> Worker:
        """A new process in `slot`, started from the restart factory, replaying what it missed
        (its joining messages are answered in `_advance`)."""
        self._recovery.lost(error)  # raises past the budget
        old = self._workers[slot]
        old.reap()
        factory = self._recovery.factory()
        new = Worker(slot, self._ctx, factory, self.closed, self._recovery.calls)
        new.bytes = old.bytes  # the slot's traffic, whoever carried it
        self._workers[slot] = new
        self._recovery.announce(error, lost_tasks, new.name)
        return new

    def _advance(self, worker: Worker) -> None:
        """Take one reply of a joining worker; send it the next call it must replay."""
        assert worker.awaiting is not None
        self._recovery.check(worker.name, worker.awaiting, worker.recv(self._wait_for(worker)))
        if worker.replay:
            call = worker.awaiting = worker.replay.popleft()
            worker.send(("call", call.method, *call.args))
        else:
            worker.awaiting = None

    def _wait_for(self, worker: Worker) -> float:
        """Its deadline: building a worker (torch, the table, a checkpoint) and its first task
        take the first; a replayed broadcast its method's; a task a task's."""
        if worker.awaiting is READY:
            return max(self._deadline.seconds(), self._deadline.first)
        if worker.awaiting is None and not worker.tasks_answered and self._deadline.fixed is None:
            return max(self._deadline.seconds(), self._deadline.first)  # its warm-up as well
        return self._deadline.seconds(worker.awaiting.method if worker.awaiting else "task")

    def _join(self, slot: int) -> None:
        """Wait until the worker in `slot` has joined, replacing it while it dies."""
        while self._workers[slot].joining:
            try:
                self._advance(self._workers[slot])
            except WorkerDied as e:
                self._replace(slot, e, 0)

    def _exchange(self, slot: int, msg: tuple[Any, ...]) -> Any:
        """Send `msg` to `slot` and return the answer, replacing a worker that dies meanwhile."""
        while True:
            self._join(slot)
            worker = self._workers[slot]
            try:
                worker.send(msg)
                return worker.recv(self._deadline.seconds(_phase(msg)))
            except WorkerDied as e:
                self._replace(slot, e, 0)

    # -- the interface ----------------------------------------------------------------------

    def map(self, tasks: Sequence[Any], full: Full | None = None) -> list[Any]:
        results: list[Any] = [None] * len(tasks)

        def on_result(i: int, result: Any) -> None:
            results[i] = result
            if full is not None and full(i, result) and self.closed.value < tasks[i].generation:
                self.close_generation(tasks[i].generation)

        self._play(deque(enumerate(tasks)), on_result, None)
        return results

    def close_generation(self, generation: int) -> None:
        """`generation`'s batch is full (first_to_finish): its tasks not dealt yet are answered
        None as they come up, and its replicas' episodes cut where they are (pool_process
        Cutter). Safe from another thread than the one that plays (a node pool's actor)."""
        self.closed.value = max(self.closed.value, generation)
        for worker in self._workers:
            worker.cut()

    def stream(self, feed: Feed, on_result: Callable[[Any, Any], None]) -> None:
        """Play (key, task) pairs as `feed` hands them over, each by the first free worker, and
        call `on_result(key, result)` as each ends, until the feed ends and all are played: a
        node pool fed range after range (es_atari/core/backends/ray_actor.py), whose workers
        never wait for one range's last task while another is queued."""
        self._play(deque(), on_result, feed)

    def _play(
        self,
        pending: deque[tuple[Any, Any]],
        on_result: Callable[[Any, Any], None],
        feed: Feed | None,
    ) -> None:
        busy: dict[int, tuple[Any, Any]] = {}  # slot -> the (key, task) it plays
        ended = feed is None

        def deal(slot: int) -> None:
            """A task for `slot`, if any is left and its worker has joined."""
            while pending and not self._workers[slot].joining:
                key, task = pending.popleft()
                if getattr(task, "generation", self.closed.value + 1) <= self.closed.value:
                    on_result(key, None)  # its generation's batch is full: not played
                    continue
                try:
                    self._workers[slot].send(("run", task))
                    busy[slot] = (key, task)
                    return
                except WorkerDied as e:  # died while idle: found out now
                    pending.appendleft((key, task))
                    self._replace(slot, e, 0)

        for slot in range(self.workers):
            deal(slot)
        while busy or (pending and any(w.joining for w in self._workers)) or not ended:
            waiting = [w for w in self._workers if w.index in busy or w.joining]
            conns: dict[Any, int] = {w.conn: w.index for w in waiting}
            idle = time.monotonic() + FEED_WAIT_S  # only the feed to wait for: looked at again
            due = min((w.since + self._wait_for(w) for w in waiting), default=idle)
            listen = [*conns, feed.wake] if feed is not None and not ended else list(conns)
            ready = wait(listen, timeout=max(0.0, due - time.monotonic()))
            if not ready:  # a worker silent past its deadline: killed, read as dead next
                for w in waiting:
                    w.overdue(self._wait_for(w))
                continue
            for conn in ready:
                if feed is not None and conn is feed.wake:
                    more, ended = feed.take()
                    pending.extend(more)
                    for slot in set(range(self.workers)) - set(busy):
                        deal(slot)
                    continue
                slot = conns[conn]
                worker = self._workers[slot]
                try:
                    if worker.joining:
                        self._advance(worker)
                    else:
                        result = worker.recv()
                        on_result(busy[slot][0], result)
                        # a first task's warm-up is not its length, nor a cut task's (None)
                        if worker.tasks_answered and result is not None:
                            self._deadline.timed(time.monotonic() - worker.since)
                        worker.tasks_answered += 1
                        del busy[slot]
                except WorkerDied as e:
                    lost = slot in busy
                    if lost:
                        pending.appendleft(busy.pop(slot))  # dealt again, first
                    self._replace(slot, e, int(lost))
                deal(slot)

    def broadcast(self, method: str, *args: Any) -> list[Any]:
        answers = self._to_all([("call", method, *args)] * self.workers)
        self._recovery.broadcasted(method, args, answers[0])
        return answers

    def split(self, method: str, *args: Any) -> list[Any]:
        """Every worker is on this machine: worker i does part i of `workers`."""
        n, machine = self.workers, self._machine
        return self._to_all([("call", method, *args, i, n, machine) for i in range(n)])

    def _to_all(self, messages: Sequence[tuple[Any, ...]]) -> list[Any]:
        """messages[i] to worker i, all sent before any answer is read; the answers in order.
        A worker that dies meanwhile is replaced and its replacement sent the same message."""
        for slot in range(self.workers):
            self._join(slot)  # a replacement first catches up on the broadcasts before this
        sent = []
        for slot, worker in enumerate(self._workers):
            try:
                worker.send(messages[slot])
                sent.append(slot)
            except WorkerDied as e:
                self._replace(slot, e, 0)
        answers = []
        for slot in range(self.workers):
            if slot in sent:
                try:
                    worker = self._workers[slot]
                    phase = _phase(messages[slot])
                    answers.append(worker.recv(self._deadline.seconds(phase)))
                    self._deadline.timed(time.monotonic() - worker.since, phase)
                    continue
                except WorkerDied as e:
                    self._replace(slot, e, 0)
            answers.append(self._exchange(slot, messages[slot]))  # joins, then answers
        return answers

    def _call_first(self, method: str, args: tuple[Any, ...]) -> Any:
        return self._exchange(0, ("call", method, *args))

    def _channels(self) -> list[Worker]:
        return self._workers

    def close(self) -> None:
        for worker in self._workers:
            worker.stop()
        for worker in self._workers:
            worker.reap()


def _phase(msg: tuple[Any, ...]) -> str:
    """The deadline's phase of a message: a call's method, else a task."""
    return str(msg[1]) if msg[0] == "call" else "task"


class Feed:
    """(key, task) pairs handed to a pool's `stream` by another thread: `put` wakes it, `end`
    says no more will come."""

    def __init__(self) -> None:
        self.wake, self._poke = multiprocessing.Pipe(duplex=False)  # what `stream` waits on
        self._lock = threading.Lock()
        self._items: list[tuple[Any, Any]] = []
        self._ended = False

    def put(self, items: Iterable[tuple[Any, Any]]) -> None:
        with self._lock:
            self._items += items
            self._poke.send_bytes(b"")

    def end(self) -> None:
        with self._lock:
            self._ended = True
            self._poke.send_bytes(b"")

    def take(self) -> tuple[list[tuple[Any, Any]], bool]:
        """What was put since the last take, and whether the feed has ended."""
        with self._lock:
            while self.wake.poll():
                self.wake.recv_bytes()
            items, self._items = self._items, []
            return items, self._ended
