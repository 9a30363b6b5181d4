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

import contextlib
import multiprocessing
import pickle
import signal
import time
import traceback
from collections import deque
from collections.abc import Callable, Sequence
from multiprocessing import get_context
from multiprocessing.connection import Connection, wait
from typing import Any

from es_atari.core.backends import WorkerDied, WorkerError, close_worker, remote_method
from es_atari.core.backends.recovery import (
    READY,
    Deadline,
    Recovery,
    Replacing,
    Replayed,
    Restart,
)
from es_atari.core.threads import pin_threads, single_threaded_children

MESSAGE_KINDS = ("run", "call", "stop")
MACHINE = "pool"  # the name a split gives the one machine of the pool's workers


def preload(factory: Callable[[], Any]) -> list[str]:
    """What the fork server imports before it forks any worker: numpy and the module that
    defines the factory's worker, with everything it imports (an Atari replica's: torch, the
    emulator; a MuJoCo replica's: no torch)."""
    target = getattr(factory, "func", factory)  # a functools.partial's function
    return ["numpy", getattr(target, "__module__", "numpy")]


def _send(conn: Connection, msg: object) -> int:
    data = pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL)
    conn.send_bytes(data)
    return len(data)


def _worker_main(conn: Connection, factory: Callable[[], Any]) -> None:
    # Ctrl-C and SIGTERM reach the whole process group; only the driver acts on them (it stops
    # at a clean point). A worker whose driver is gone sees its pipe close and exits.
    # SIGUSR2 too: Slurm's warning before a time limit or a preemption (submitit asks for it)
    # reaches every process of the job; the driver checkpoints, a worker must not die of it.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGUSR2, signal.SIG_IGN)
    worker = None
    try:
        pin_threads()
        worker = factory()
        _send(conn, ("ok", None))
        while True:
            kind, *args = pickle.loads(conn.recv_bytes())
            if kind == "run":
                reply = worker.run(*args)
            elif kind == "call":
                reply = remote_method(worker, args[0])(*args[1:])
            elif kind == "stop":
                return
            else:
                raise ValueError(
                    f"unknown message kind {kind!r}; valid: {', '.join(MESSAGE_KINDS)}"
                )
            _send(conn, ("ok", reply))
    except (EOFError, KeyboardInterrupt):
        return
    except BaseException as e:
        with contextlib.suppress(OSError):  # the driver may be gone already
            summary = f"{type(e).__name__}: {e}".splitlines()[0]
            _send(conn, ("error", summary, traceback.format_exc()))
    finally:  # however it ends: its environment, and its machine's gradient file (/dev/shm)
        with contextlib.suppress(Exception):
            close_worker(worker)


def _exit_status(code: int | None) -> str:
    if code is None:
        return "unknown exit status"
    if code < 0:
        with contextlib.suppress(ValueError):
            return f"exit status {code} ({signal.Signals(-code).name})"
    return f"exit status {code}"


class _Worker:
    """One worker process in slot `index`. Until it has built its worker and replayed
    `replay`, it is joining: each reply it sends answers `awaiting`."""

    def __init__(
        self, index: int, ctx: Any, factory: Callable[[], Any], replay: Sequence[Replayed] = ()
    ) -> None:
        self.index = index
        self.conn, child = ctx.Pipe(duplex=True)
        self.process = ctx.Process(
            target=_worker_main, args=(child, factory), name=f"es-worker-{index}", daemon=True
        )
        self.process.start()
        child.close()
        self.bytes = 0
        self.replay = deque(replay)
        self.awaiting: Replayed | None = READY  # the first reply says it is built
        self.since = time.monotonic()  # when it was last sent something (or started)
        self.silent_for: float | None = None  # set when it was killed for its silence
        # its first task also warms it up (numba compiles, a video's GL context): timed apart
        self.tasks_answered = 0

    @property
    def name(self) -> str:
        return f"worker {self.index} (pid {self.process.pid})"

    @property
    def joining(self) -> bool:
        return self.awaiting is not None

    def send(self, msg: object) -> None:
        try:
            self.bytes += _send(self.conn, msg)
        except OSError:
            raise self._died() from None
        self.since = time.monotonic()

    def overdue(self, deadline: float) -> bool:
        """Silent for longer than `deadline` since it was last sent something: killed, so that
        its pipe closes and the next read finds it dead (a stopped or deadlocked process would
        otherwise hold the run forever)."""
        silent = time.monotonic() - self.since
        if silent <= deadline or not self.process.is_alive():
            return False
        self.silent_for = silent
        self.process.kill()
        return True

    def recv(self, deadline: float | None = None) -> Any:
        """The next reply; a worker silent past `deadline` seconds is killed and counts dead."""
        if deadline is not None:
            while not self.conn.poll(max(0.0, self.since + deadline - time.monotonic())):
                if self.overdue(deadline):
                    break
        try:
            data = self.conn.recv_bytes()
        except (EOFError, OSError):
            raise self._died() from None
        self.bytes += len(data)
        kind, *body = pickle.loads(data)
        if kind == "error":
            summary, details = body
            raise WorkerError(f"{self.name} failed: {summary}", details)
        return body[0]

    def _died(self) -> WorkerDied:
        self.process.join(timeout=5)
        if self.silent_for is not None:
            return WorkerDied(
                f"{self.name} was silent for {self.silent_for:.0f} s (past the deadline, "
                "backend.deadline_s): killed as hung"
            )
        return WorkerDied(f"{self.name} died with {_exit_status(self.process.exitcode)}")

    def stop(self) -> None:
        if self.process.is_alive():
            with contextlib.suppress(OSError):
                _send(self.conn, ("stop",))

    def reap(self) -> None:
        self.process.join(timeout=10)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(timeout=5)
        self.conn.close()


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
        self._workers = [_Worker(i, self._ctx, factory) for i in range(workers)]
        self.workers = workers
        try:
            for i in range(workers):
                self._join(i)  # built and ready
        except BaseException:
            self.close()
            raise

    # -- failures ---------------------------------------------------------------------------

    def _replace(self, slot: int, error: WorkerDied, lost_tasks: int) -> _Worker:
        """A new process in `slot`, started from the restart factory, replaying what it missed
        (its joining messages are answered in `_advance`)."""
        self._recovery.lost(error)  # raises past the budget
        old = self._workers[slot]
        old.reap()
        new = _Worker(slot, self._ctx, self._recovery.factory(), self._recovery.calls)
        new.bytes = old.bytes  # the slot's traffic, whoever carried it
        self._workers[slot] = new
        self._recovery.announce(error, lost_tasks, new.name)
        return new

    def _advance(self, worker: _Worker) -> None:
        """Take one reply of a joining worker; send it the next call it must replay."""
        assert worker.awaiting is not None
        self._recovery.check(worker.name, worker.awaiting, worker.recv(self._wait_for(worker)))
        if worker.replay:
            call = worker.awaiting = worker.replay.popleft()
            worker.send(("call", call.method, *call.args))
        else:
            worker.awaiting = None

    def _wait_for(self, worker: _Worker) -> float:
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

    def map(self, tasks: Sequence[Any]) -> list[Any]:
        results: list[Any] = [None] * len(tasks)
        pending = deque(enumerate(tasks))
        busy: dict[int, int] = {}  # slot -> index of the task it plays

        def deal(slot: int) -> None:
            """A task for `slot`, if any is left and its worker has joined."""
            while pending and not self._workers[slot].joining:
                index, task = pending.popleft()
                try:
                    self._workers[slot].send(("run", task))
                    busy[slot] = index
                    return
                except WorkerDied as e:  # died while idle: found out now
                    pending.appendleft((index, task))
                    self._replace(slot, e, 0)

        for slot in range(self.workers):
            deal(slot)
        while busy or (pending and any(w.joining for w in self._workers)):
            waiting = [w for w in self._workers if w.index in busy or w.joining]
            conns = {w.conn: w.index for w in waiting}
            due = min(w.since + self._wait_for(w) for w in waiting)
            ready = wait(list(conns), timeout=max(0.0, due - time.monotonic()))
            if not ready:  # a worker silent past its deadline: killed, read as dead next
                for w in waiting:
                    w.overdue(self._wait_for(w))
                continue
            for conn in ready:
                slot = conns[conn]
                worker = self._workers[slot]
                try:
                    if worker.joining:
                        self._advance(worker)
                    else:
                        results[busy[slot]] = worker.recv()
                        if worker.tasks_answered:  # a first task's warm-up is not its length
                            self._deadline.timed(time.monotonic() - worker.since)
                        worker.tasks_answered += 1
                        del busy[slot]
                except WorkerDied as e:
                    lost = slot in busy
                    if lost:
                        index = busy.pop(slot)
                        pending.appendleft((index, tasks[index]))  # dealt again, first
                    self._replace(slot, e, int(lost))
                deal(slot)
        return results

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

    def _channels(self) -> list[_Worker]:
        return self._workers

    def close(self) -> None:
        for worker in self._workers:
            worker.stop()
        for worker in self._workers:
            worker.reap()


def _phase(msg: tuple[Any, ...]) -> str:
    """The deadline's phase of a message: a call's method, else a task."""
    return str(msg[1]) if msg[0] == "call" else "task"
