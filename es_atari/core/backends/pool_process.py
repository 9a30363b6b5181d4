"""One worker process of es_atari/core/backends/pool.py's pool: the loop it runs (`worker_main`)
and the driver's handle on it (`Worker`: its pipe, its deadline, its replay while it joins).
The wire protocol is pool.py's."""

from __future__ import annotations

import contextlib
import os
import pickle
import signal
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable, Sequence
from multiprocessing.connection import Connection
from typing import Any

from es_atari.core.backends import WorkerDied, WorkerError, close_worker, remote_method
from es_atari.core.backends.recovery import READY, Replayed
from es_atari.core.threads import pin_threads

MESSAGE_KINDS = ("run", "call", "stop")
CUT_SIGNAL = signal.SIGUSR1  # first_to_finish: "your generation's batch is full"


RETRY_CUT_S = 0.01  # a cut that came during a numba compile is tried again this often


def numba_compiling() -> bool:
    """Whether this process's thread is inside numba's compiler (a kernel compiled or loaded
    from its cache on first use), which holds state from one compile to the next: its typing
    registries are generators, and an exception raised inside one ends it for good, so that
    every later compile in the process fails (RuntimeError: generator raised StopIteration,
    from numba/core/typing/templates.py new_registrations)."""
    lock = sys.modules.get("numba.core.compiler_lock")
    return lock is not None and bool(lock.global_compiler_lock.is_locked())


class Cut(Exception):
    """Raised in a worker's task by CUT_SIGNAL once the task's generation is closed."""


class Cutter:
    """Plays a worker's tasks, and cuts one short when its generation's batch is full
    (es_atari/core/batches.py): the driver sets `closed` to that generation and sends
    CUT_SIGNAL. A task of a closed generation is not started; one playing stops at its next
    Python bytecode (an emulator or simulator step ends first) and answers None, its env to
    be reset by the next episode. The signal finds nothing to cut between tasks, and waits
    out a numba compile (`numba_compiling`)."""

    def __init__(self, closed: Any) -> None:
        self.closed, self.playing, self.was_cut = closed, None, False
        signal.signal(CUT_SIGNAL, self._signalled)

    def _signalled(self, signum: int, frame: Any) -> None:
        if self.playing is None or self.closed.value < self.playing:
            return
        if numba_compiling():  # cut once it is done: the signal again, RETRY_CUT_S later
            threading.Timer(RETRY_CUT_S, os.kill, (os.getpid(), CUT_SIGNAL)).start()
            return
        self.playing, self.was_cut = None, True
        raise Cut

    def run(self, worker: Any, task: Any) -> Any:
        generation = getattr(task, "generation", None)
        if generation is not None and self.closed.value >= generation:
            return None
        self.was_cut = False
        try:
            self.playing = generation
            result = worker.run(task)
            self.playing = None
            return None if self.was_cut else result  # a cut some code swallowed: cut still
        except BaseException:
            # Cut, or what the code it landed in made of it (raised inside a generator, it
            # comes out as RuntimeError): the episode was cut, not failed
            if self.was_cut:
                return None
            raise
        finally:
            self.playing = None


def send_message(conn: Connection, msg: object) -> int:
    data = pickle.dumps(msg, protocol=pickle.HIGHEST_PROTOCOL)
    conn.send_bytes(data)
    return len(data)


def worker_main(conn: Connection, factory: Callable[[], Any], closed: Any) -> None:
    # Ctrl-C and SIGTERM reach the whole process group; only the driver acts on them (it stops
    # at a clean point). A worker whose driver is gone sees its pipe close and exits.
    # SIGUSR2 too: Slurm's warning before a time limit or a preemption (submitit asks for it)
    # reaches every process of the job; the driver checkpoints, a worker must not die of it.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    signal.signal(signal.SIGUSR2, signal.SIG_IGN)
    worker = None
    cutter = Cutter(closed)
    try:
        pin_threads()
        worker = factory()
        send_message(conn, ("ok", None))
        while True:
            kind, *args = pickle.loads(conn.recv_bytes())
            if kind == "run":
                reply = cutter.run(worker, args[0])
            elif kind == "call":
                reply = remote_method(worker, args[0])(*args[1:])
            elif kind == "stop":
                return
            else:
                raise ValueError(
                    f"unknown message kind {kind!r}; valid: {', '.join(MESSAGE_KINDS)}"
                )
            send_message(conn, ("ok", reply))
    except (EOFError, KeyboardInterrupt):
        return
    except BaseException as e:
        with contextlib.suppress(OSError):  # the driver may be gone already
            summary = f"{type(e).__name__}: {e}".splitlines()[0]
            send_message(conn, ("error", summary, traceback.format_exc()))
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


class Worker:
    """One worker process in slot `index`. Until it has built its worker and replayed
    `replay`, it is joining: each reply it sends answers `awaiting`."""

    def __init__(
        self,
        index: int,
        ctx: Any,
        factory: Callable[[], Any],
        closed: Any,
        replay: Sequence[Replayed] = (),
    ) -> None:
        self.index = index
        self.conn, child = ctx.Pipe(duplex=True)
        self.process = ctx.Process(
            target=worker_main,
            args=(child, factory, closed),
            name=f"es-worker-{index}",
            daemon=True,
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
            self.bytes += send_message(self.conn, msg)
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

    def cut(self) -> None:
        """Its task cut short, if it plays one of a closed generation (Cutter)."""
        if self.process.pid is not None and self.process.is_alive():
            with contextlib.suppress(OSError):
                os.kill(self.process.pid, CUT_SIGNAL)

    def stop(self) -> None:
        if self.process.is_alive():
            with contextlib.suppress(OSError):
                send_message(self.conn, ("stop",))

    def reap(self) -> None:
        self.process.join(timeout=10)
        if self.process.is_alive():
            self.process.terminate()
            self.process.join(timeout=5)
        self.conn.close()
