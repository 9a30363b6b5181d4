"""A process pool of replicas (the seed's Algorithm 2 on one machine).

Each worker process builds its own Replica from the spec (theta from the seed, the noise table
memory-mapped, the VBN batch read from the run directory). Per generation the driver:

  1. deals out tasks (member numbers and no-op counts) one at a time to whichever worker is free,
     so a worker with short episodes takes more of them;
  2. gathers one Result (return, steps, frames) per task;
  3. sends the full vector of returns to every worker; each applies `tell` to its own replica and
     answers with the sha256 of its new theta, which the driver compares.

Messages are pickled by hand so their bytes can be counted: per generation a worker exchanges a
few kilobytes, never a parameter vector. Workers are started with "spawn" (no inherited torch or
emulator state) and with one BLAS/OpenMP thread each.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import pickle
import signal
import traceback
from collections import deque
from multiprocessing import get_context
from multiprocessing.connection import Connection, wait

import numpy as np

from es_atari.replica import Replica, ReplicaSpec, Result, Task
from es_atari.strategy import TellInfo

THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


class WorkerError(RuntimeError):
    """A worker raised, or its process died."""


def _send(conn: Connection, msg: object) -> int:
    data = pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL)
    conn.send_bytes(data)
    return len(data)


def _worker_main(conn: Connection, spec: ReplicaSpec) -> None:
    # Ctrl-C and SIGTERM reach the whole process group; only the driver acts on them (it stops
    # at a clean point). A worker whose driver is gone sees its pipe close and exits.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        replica = Replica(spec)
        _send(conn, ("ready", replica.theta_sha256))
        while True:
            msg = pickle.loads(conn.recv_bytes())
            kind = msg[0]
            if kind == "run":
                _send(conn, ("result", replica.run(msg[1])))
            elif kind == "tell":
                _send(conn, ("told", replica.tell(msg[1], msg[2])))
            elif kind == "save":
                replica.save_theta(msg[1])
                _send(conn, ("saved",))
            elif kind == "checkpoint":
                _send(conn, ("checkpointed", replica.save_checkpoint(msg[1])))
            elif kind == "stop":
                return
    except (EOFError, KeyboardInterrupt):
        return
    except BaseException:
        with contextlib.suppress(OSError):  # the driver may be gone already
            _send(conn, ("error", traceback.format_exc()))


class _Worker:
    def __init__(self, index: int, ctx, spec: ReplicaSpec) -> None:
        self.index = index
        self.conn, child = ctx.Pipe(duplex=True)
        self.process = ctx.Process(
            target=_worker_main, args=(child, spec), name=f"es-worker-{index}", daemon=True
        )
        self.process.start()
        child.close()
        self.bytes = 0

    def send(self, msg: object) -> None:
        self.bytes += _send(self.conn, msg)

    def recv(self) -> tuple:
        try:
            data = self.conn.recv_bytes()
        except (EOFError, OSError):
            self.process.join(timeout=5)
            raise WorkerError(
                f"worker {self.index} died (exit code {self.process.exitcode})"
            ) from None
        self.bytes += len(data)
        msg = pickle.loads(data)
        if msg[0] == "error":
            raise WorkerError(f"worker {self.index} failed:\n{msg[1]}")
        return msg


class PoolBackend:
    def __init__(self, spec: ReplicaSpec, workers: int) -> None:
        if workers < 1:
            raise ValueError(f"workers={workers}; valid: an integer >= 1")
        for name in THREAD_ENV:
            os.environ[name] = "1"  # inherited by the spawned workers before numpy loads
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
        self._workers = [_Worker(i, ctx, spec) for i in range(workers)]
        self.workers = workers
        try:
            self.initial_sha256 = [w.recv()[1] for w in self._workers]
        except BaseException:
            self.close()
            raise

    def evaluate(self, tasks: list[Task]) -> list[Result]:
        pending = deque(tasks)
        busy: dict[Connection, _Worker] = {}
        for worker in self._workers:
            if not pending:
                break
            worker.send(("run", pending.popleft()))
            busy[worker.conn] = worker
        results: list[Result] = []
        while busy:
            for conn in wait(list(busy)):
                worker = busy.pop(conn)
                _, result = worker.recv()
                results.append(result)
                if pending:
                    worker.send(("run", pending.popleft()))
                    busy[conn] = worker
        return results

    def tell(self, generation: int, returns: np.ndarray) -> list[TellInfo]:
        for worker in self._workers:
            worker.send(("tell", generation, returns))
        return [worker.recv()[1] for worker in self._workers]

    def save_checkpoint(self, path: str) -> str:
        self._workers[0].send(("checkpoint", path))
        return self._workers[0].recv()[1]

    def save_theta(self, path: str) -> None:
        self._workers[0].send(("save", path))
        self._workers[0].recv()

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
