"""Workers that die: what a replacement needs to catch up, and when to give up.

A worker process can die at any moment (killed, out of memory, its node lost). Its unfinished
task is dealt again to a live worker, and a replacement is started in its place and brought to
the state the others are in. That state is the product of the broadcasts the workers received
(Algorithm 2's `tell`: each replica applies every update itself), so a replacement is built by
the current *restart factory* and then replays, in order, the broadcasts made since that factory
was set. For training, the restart factory is "a replica from the run's newest checkpoint"
(es_atari/core/checkpoint.py `restart_point`), set again after every checkpoint, so the replay
is at most `checkpoint.every` updates of scalars: indices and returns, never a parameter vector.

Why replay rather than copy a live replica's theta and Adam moments: the replay keeps "no
parameter vector crosses a process boundary" true without exception, needs nothing from a live
worker (which may be the next to die), and is checked for free: every replayed broadcast's
answer (for `tell`, the new theta's sha256 and norms) must equal the one the live workers gave.
Its cost, one update per generation since the checkpoint, is paid only on a failure.

Tasks are functions of their description (seed, generation, noise index, no-ops), so a task
played again gives the same result and the run's parameters are those of a run where nothing
died. A worker that raises (a bug, a bad config) is not replaced: the same code would raise
again. Past `max_failures` deaths between two `failures()` calls (one generation in training),
the backend gives up with the last death's one-line message.
"""

from __future__ import annotations

import logging
import pickle
import statistics
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from es_atari.core.backends import WorkerDied, WorkerError
from es_atari.core.backends.base import in_two_rounds
from es_atari.core.confdir import default

log = logging.getLogger("es_atari")

# After a successful call(method, *args): None, or a new restart point: a driver-side callable
# that gives the factory a replacement is built by, asked at each replacement (so that it can
# read what the driver writes after the call, such as a checkpoint's manifest).
Restart = Callable[[str, tuple[Any, ...]], Callable[[], Callable[[], Any]] | None]


@dataclass(frozen=True)
class Replayed:
    """A broadcast as a replacement replays it, with the answer the live workers gave."""

    method: str
    args: tuple[Any, ...]
    answer: bytes  # pickled: answers are compared byte for byte (numpy arrays, NaN included)


# What a worker's first reply answers: it has built its worker (pool: the reply is None).
READY = Replayed("ready", (), pickle.dumps(None, protocol=pickle.HIGHEST_PROTOCOL))


def same_answer(call: Replayed, answer: Any) -> bool:
    return pickle.dumps(answer, protocol=pickle.HIGHEST_PROTOCOL) == call.answer


class Recovery:
    """The restart factory, the broadcasts since it was set, and the failure count."""

    def __init__(
        self, factory: Callable[[], Any], max_failures: int, restart: Restart | None = None
    ) -> None:
        self.point: Callable[[], Callable[[], Any]] = lambda: factory
        self.calls: list[Replayed] = []
        self.max_failures = max_failures
        self.restart = restart
        self.failures = 0  # since the last take_failures()

    def broadcasted(self, method: str, args: tuple[Any, ...], answer: Any) -> None:
        data = pickle.dumps(answer, protocol=pickle.HIGHEST_PROTOCOL)
        self.calls.append(Replayed(method, args, data))

    def called(self, method: str, args: tuple[Any, ...]) -> None:
        point = self.restart(method, args) if self.restart else None
        if point is not None:
            self.point, self.calls = point, []

    def factory(self) -> Callable[[], Any]:
        """What the next replacement is built by; its replay is `calls`."""
        return self.point()

    def lost(self, error: WorkerDied) -> None:
        """Count a death; past the budget, give up with its message (the run stops)."""
        self.failures += 1
        if self.failures > self.max_failures:
            if self.max_failures == 0:
                raise WorkerError(str(error)) from None
            raise WorkerError(
                f"{error}; {self.failures} worker failures in one generation, more than "
                f"backend.max_failures_per_generation={self.max_failures}"
            ) from None

    def take_failures(self) -> int:
        n, self.failures = self.failures, 0
        return n

    def check(self, name: str, call: Replayed, answer: Any) -> None:
        if not same_answer(call, answer):
            raise WorkerError(
                f"{name} disagrees with the live workers after replaying {call.method}: "
                "its state is not theirs"
            )

    def announce(self, error: WorkerDied, lost_tasks: int, replacement: str) -> None:
        """The failure's line on the terminal."""
        log.warning(
            "%s; %d task(s) dealt again; %s started in its place, replaying %d broadcast(s) "
            "(failure %d of at most %d this generation)",
            error,
            lost_tasks,
            replacement,
            len(self.calls),
            self.failures,
            self.max_failures,
        )


def _configured(key: str) -> Callable[[], float]:
    return lambda: float(default("backend")[key])


TIMED = 32  # the answers of a phase its deadline is the median of (the newest)


@dataclass
class Deadline:
    """How long a worker may stay silent in one phase before it is taken for hung: a fixed
    number of seconds, or `factor` times the median of that phase's recent answers (at least
    `minimum`; `first` until one is timed). A phase is what the answer is for: "task" (one
    task; a range of n is allowed n of them), "start" (an actor built), or a method the driver
    sends (share_gradient, tell, save_checkpoint), each as slow as it is, so a hung worker
    costs a few of its phase's median answers, never the slowest thing the run did. Episode
    lengths vary by orders of magnitude between kinds and budgets; the run's own answers say
    what is slow for it. Only answers of a worker that was built and caught up are timed (a
    replacement's build and replay would lengthen its first answer, and every deadline after).
    Training passes the run's backend config; what is not given (a backend built by a tool)
    is config.yaml's default."""

    fixed: float | None = None
    factor: float = field(default_factory=_configured("deadline_factor"))
    minimum: float = field(default_factory=_configured("deadline_min_s"))
    first: float = field(default_factory=_configured("deadline_first_s"))
    answers: dict[str, deque[float]] = field(default_factory=dict)

    def seconds(self, phase: str = "task") -> float:
        if self.fixed is not None:
            return self.fixed
        if not (seen := self.answers.get(phase)):
            return self.first
        return max(self.minimum, self.factor * statistics.median(seen))

    def known(self, phase: str = "task") -> bool:
        """Whether `phase` has a timed answer (else its deadline is `first`, for a whole call)."""
        return self.fixed is not None or bool(self.answers.get(phase))

    def timed(self, seconds: float, phase: str = "task") -> None:
        self.answers.setdefault(phase, deque(maxlen=TIMED)).append(seconds)


class Replacing:
    """What the pool and the Ray backend share above their transports: calls, which are never
    replayed, and the counters the training log reads."""

    _recovery: Recovery

    def _channels(self) -> Sequence[Any]:
        """The per-worker connections, each counting the bytes it carried (`.bytes`)."""
        raise NotImplementedError

    def _call_first(self, method: str, args: tuple[Any, ...]) -> Any:
        """`method(*args)` on worker 0, replacing it first if it died."""
        raise NotImplementedError

    def split_then_broadcast(
        self, split: str, split_args: tuple[Any, ...], method: str, args: tuple[Any, ...]
    ) -> tuple[list[Any], list[Any], float]:
        """The split's round, then the broadcast's (a pool's pipes: each costs little)."""
        return in_two_rounds(self, split, split_args, method, args)  # type: ignore[arg-type]

    def call(self, method: str, *args: Any) -> Any:
        """Worker 0's answer. A call must not change a worker's state (it is not replayed)."""
        answer = self._call_first(method, args)
        self.restart_from(method, args)
        return answer

    def restart_from(self, method: str, args: tuple[Any, ...]) -> None:
        """A worker answered call(method, *args), this backend's or another's (es_atari/core/
        backends/ray_actor.py: a node's pool): the replacements start from what it wrote."""
        self._recovery.called(method, args)

    def traffic_bytes(self) -> list[int]:
        """Bytes each worker exchanged since the last call (then counted from 0 again)."""
        counts = [channel.bytes for channel in self._channels()]
        for channel in self._channels():
            channel.bytes = 0
        return counts

    def failures(self) -> int:
        return self._recovery.take_failures()
