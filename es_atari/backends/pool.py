"""A process pool of workers (the paper's Algorithm 2 on one machine, when they are replicas).

Each worker process builds its own worker object from the factory (a Replica: theta from the
seed, the noise table memory-mapped, the VBN batch read from the run directory). Messages are
pickled by hand so their bytes can be counted: per generation a training worker exchanges a few
kilobytes, never a parameter vector. Workers are started with "spawn" (no inherited torch or
emulator state) and with one BLAS/OpenMP thread each.

The wire protocol, driver -> worker:
    ("run", task)              answered ("ok", worker.run(task))
    ("call", method, *args)    answered ("ok", worker.method(*args))
    ("stop",)                  the worker exits
Anything else is answered ("error", ...), as is any exception in the worker: the driver never
waits on a message the worker did not understand.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import pickle
import signal
import traceback
from collections import deque
from collections.abc import Callable, Sequence
from multiprocessing import get_context
from multiprocessing.connection import Connection, wait
from typing import Any

from es_atari.backends import WorkerError, remote_method
from es_atari.threads import pin_threads, single_threaded_children

MESSAGE_KINDS = ("run", "call", "stop")


def _send(conn: Connection, msg: object) -> int:
    data = pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL)
    conn.send_bytes(data)
    return len(data)


def _worker_main(conn: Connection, factory: Callable[[], Any]) -> None:
    # Ctrl-C and SIGTERM reach the whole process group; only the driver acts on them (it stops
    # at a clean point). A worker whose driver is gone sees its pipe close and exits.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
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


def _exit_status(code: int | None) -> str:
    if code is None:
        return "unknown exit status"
    if code < 0:
        with contextlib.suppress(ValueError):
            return f"exit status {code} ({signal.Signals(-code).name})"
    return f"exit status {code}"


class _Worker:
    def __init__(self, index: int, ctx: Any, factory: Callable[[], Any]) -> None:
        self.index = index
        self.conn, child = ctx.Pipe(duplex=True)
        self.process = ctx.Process(
            target=_worker_main, args=(child, factory), name=f"es-worker-{index}", daemon=True
        )
        self.process.start()
        child.close()
        self.bytes = 0

    @property
    def name(self) -> str:
        return f"worker {self.index} (pid {self.process.pid})"

    def send(self, msg: object) -> None:
        try:
            self.bytes += _send(self.conn, msg)
        except OSError:
            raise self._died() from None

    def recv(self) -> Any:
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

    def _died(self) -> WorkerError:
        self.process.join(timeout=5)
        return WorkerError(f"{self.name} died with {_exit_status(self.process.exitcode)}")


class PoolBackend:
    def __init__(self, factory: Callable[[], Any], workers: int) -> None:
        if workers < 1:
            raise ValueError(f"workers={workers}; valid: an integer >= 1")
        single_threaded_children()
        # A spawned child re-applies its parent's global start method; inside a joblib (loky)
        # sweep job that is "loky", which a plain child cannot set. Make it plain spawn.
        if multiprocessing.get_start_method(allow_none=True) not in (
            None,
            "spawn",
            "fork",
            "forkserver",
        ):
            multiprocessing.set_start_method("spawn", force=True)
        ctx = get_context("spawn")
        self._workers = [_Worker(i, ctx, factory) for i in range(workers)]
        self.workers = workers
        try:
            for worker in self._workers:
                worker.recv()  # built and ready
        except BaseException:
            self.close()
            raise

    def map(self, tasks: Sequence[Any]) -> list[Any]:
        results: list[Any] = [None] * len(tasks)
        pending = deque(enumerate(tasks))
        busy: dict[Connection, tuple[_Worker, int]] = {}

        def deal(worker: _Worker) -> None:
            index, task = pending.popleft()
            worker.send(("run", task))
            busy[worker.conn] = (worker, index)

        for worker in self._workers:
            if pending:
                deal(worker)
        while busy:
            for conn in wait(list(busy)):
                worker, index = busy.pop(conn)  # type: ignore[index]
                results[index] = worker.recv()
                if pending:
                    deal(worker)
        return results

    def broadcast(self, method: str, *args: Any) -> list[Any]:
        for worker in self._workers:
            worker.send(("call", method, *args))
        return [worker.recv() for worker in self._workers]

    def call(self, method: str, *args: Any) -> Any:
        self._workers[0].send(("call", method, *args))
        return self._workers[0].recv()

    def traffic_bytes(self) -> list[int]:
        counts = [w.bytes for w in self._workers]
        for w in self._workers:
            w.bytes = 0
        return counts

    def close(self) -> None:
        for worker in self._workers:
            if worker.process.is_alive():
                with contextlib.suppress(OSError):
                    _send(worker.conn, ("stop",))
        for worker in self._workers:
            worker.process.join(timeout=10)
            if worker.process.is_alive():
                worker.process.terminate()
                worker.process.join(timeout=5)
            worker.conn.close()
