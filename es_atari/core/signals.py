"""The signals that stop a training run: a stop at the end of the generation (SIGINT, SIGTERM,
a scheduler's preemption signal), asked for by a signal or, from a thread, in-process
(`request_stop`); the handlers a library may replace, kept; Ctrl-C held off while an outcome is
written. es_atari/core/rundir.py records what the stop leaves in the run directory."""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import threading
from collections.abc import Callable, Iterator
from typing import Any

log = logging.getLogger("es_atari")


class Interrupted(Exception):
    """Training stopped by a signal after writing a checkpoint."""

    def __init__(self, signum: int, what: str, command: str) -> None:
        super().__init__(f"{what}. Continue with: {command}")
        self.signum = signum
        self.what = what  # the log's line
        self.command = command  # printed once more by the command line, alone
        # The handler the signal had before training took it over (submitit's, which requeues
        # the job); RunDir.outcome_recorded calls it once status.json says "interrupted".
        self.chained: Callable[[int, Any], Any] | None = None


@contextlib.contextmanager
def ctrl_c_ignored() -> Iterator[None]:
    """While the outcome is written: a Ctrl-C then (the run is ending anyway) would stop the
    write and leave status.json saying "running"."""
    try:
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread: signals are not ours to handle
        previous = None
    try:
        yield
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


def preempt_signals() -> tuple[signal.Signals, ...]:
    """The signals a scheduler sends before it kills a job: SIGUSR2 (submitit's default, also
    what it asks Slurm for with --signal), and the one $SUBMITIT_PREEMPT_SIGNAL names."""
    found = [signal.SIGUSR2]
    named = os.environ.get("SUBMITIT_PREEMPT_SIGNAL", "").strip().upper().removeprefix("SIG")
    extra = getattr(signal, f"SIG{named}", None) if named else None
    if isinstance(extra, signal.Signals) and extra not in found:
        found.append(extra)
    return tuple(found)


def _name(signum: int) -> str:
    return signal.Signals(signum).name


signal_name = _name


def stop_requested() -> int | None:
    """The signal that asked the running loop to stop, if one did: a start that waits on the
    network (joining a Ray cluster) looks, so that it stops at once rather than after a
    generation that has not begun."""
    with _running_stop_lock:
        return _running_stop[-1].stop.get("signum") if _running_stop else None


@contextlib.contextmanager
def signal_handlers_kept() -> Iterator[None]:
    """SIGINT's and SIGTERM's handlers as they were before the block, whatever it installs:
    the training loop's stop at the end of a generation (`stop_signals`), which a library may
    replace (ray.init: SIGTERM exits at once, with a traceback)."""
    names = (signal.SIGINT, signal.SIGTERM)
    before = {sig: signal.getsignal(sig) for sig in names}
    try:
        yield
    finally:
        if threading.current_thread() is threading.main_thread():
            for sig, handler in before.items():
                if handler is not None:
                    signal.signal(sig, handler)


# The training loop's stop_signals while it runs, for request_stop (a thread's).
_running_stop: list[stop_signals] = []
_running_stop_lock = threading.Lock()


def request_stop(signum: int) -> bool:
    """From any thread: stop the running training loop at the end of its generation, as
    `signum` would. False when no loop runs (not yet begun, or ended): unlike a signal sent to
    this process, it can never find the default handler, which would kill the process between
    the loop's end and the job's."""
    with _running_stop_lock:
        if not _running_stop:
            return False
        _running_stop[-1].handle(signum, None)
        return True


class stop_signals:
    """SIGINT / SIGTERM / the preemption signals: the first asks for a stop at the end of the
    generation (the returned dict gets its number); a second SIGINT raises KeyboardInterrupt at
    once. On the way out, an Interrupted gets the handler its signal had before, if that was a
    function (RunDir.outcome_recorded calls it)."""

    def __enter__(self) -> dict[str, int]:
        self.stop: dict[str, int] = {}
        self.previous: dict[int, Any] = {}
        for sig in (signal.SIGINT, signal.SIGTERM, *preempt_signals()):
            self.previous[sig] = signal.signal(sig, self.handle)
        with _running_stop_lock:
            _running_stop.append(self)
        return self.stop

    def handle(self, signum: int, _frame: Any) -> None:
        if self.stop:
            if signum == signal.SIGINT:
                raise KeyboardInterrupt
            return  # already stopping at the end of this generation
        self.stop["signum"] = signum
        log.warning(
            "%s: stopping after this generation with a checkpoint (Ctrl-C again: stop now)",
            _name(signum),
        )

    def __exit__(self, _type: object, exc: object, _tb: object) -> None:
        with _running_stop_lock:
            _running_stop.remove(self)
        for sig, old in self.previous.items():
            signal.signal(sig, old)
        if isinstance(exc, Interrupted) and exc.signum in preempt_signals():
            old = self.previous.get(exc.signum)
            if callable(old):
                exc.chained = old
