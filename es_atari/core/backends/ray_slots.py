"""The driver's record of each Ray actor of es_atari/core/backends/ray.py (a slot: its handle,
node, calls in flight and replay) and of each call it sent (what, to time it by, to send again)."""

from __future__ import annotations

import contextlib
import logging
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import ray

from es_atari.core.backends.base import WorkerError
from es_atari.core.backends.recovery import Deadline, Recovery, Replayed

log = logging.getLogger("es_atari")


@dataclass(eq=False)
class Slot:
    index: int
    handle: Any
    where: Any  # its first call's ref, answered once it has started
    name: str = ""
    node: str = ""
    ip: str = ""
    bytes: int = 0
    unchecked: list[tuple[Any, Replayed]] = field(default_factory=list)  # replayed, not yet read
    queue: deque[Call] = field(default_factory=deque)  # its calls in flight, in order
    silent_for: float | None = None  # set when it was killed for its silence
    unavailable: float | None = None  # since when its calls fail as unavailable
    started: bool = False  # it has been built, its node set up (see _started)
    after: Slot | None = None  # the dead actor it replaces (its node may be lost yet)
    fed: tuple[int, int] | None = None  # a node pool's range sent last, answered by no call yet
    launched: float = field(default_factory=time.monotonic)


@dataclass(eq=False)
class Call:
    slot: Slot
    ref: Any
    args: tuple[Any, ...]  # what was sent, to send again
    lo: int = 0  # a map's tasks [lo, hi); _to_all's: the slot's place, lo
    hi: int = 1
    clock: float | None = None  # when its actor took it up (None: queued behind another)
    phase: str = "task"  # what its deadline is timed as (recovery.Deadline)
    timed: bool = True  # its actor was built and caught up when it was sent: its time counts


class Unavailable(Exception):
    """An idempotent call failed as unavailable: send it again."""


def kill(slot: Slot, silent_for: float | None = None) -> None:  # silent past its deadline
    slot.silent_for = slot.silent_for if silent_for is None else silent_for
    with contextlib.suppress(Exception):
        ray.kill(slot.handle, no_restart=True)


def start_allowed(d: Deadline) -> float:
    """How long a replacement may take to be built (its `where` answered; its replay comes
    after): a few median starts, the first deadline while none is timed."""
    return d.seconds("start") if d.known("start") else d.first


def allowed(d: Deadline, more: int, c: Call) -> float:
    """How long `c` may take once its actor took it up: a few median answers of its phase
    (n tasks: n of a task's; a node pool `more`, a task per replica, for its own deadline
    inside), the phase's first untimed; an actor not built yet its start and replay too."""
    more = more if c.phase == "task" else 0
    seconds = d.seconds(c.phase) * (c.hi - c.lo + more) if d.known(c.phase) else d.first
    if not c.slot.started:
        seconds += d.seconds("start") if d.known("start") else d.first
    return seconds + sum(d.seconds(r.method) for _, r in c.slot.unchecked)


def next_call(slots: list[Slot], allowed: Callable[[Call], float], first: float) -> Call | None:
    """The first call in flight on `slots` to end; None past the nearest of their deadlines
    (`allowed`; `first` seconds while none is timed yet), whose actors are then killed."""
    calls = {c.ref: c for s in slots for c in s.queue}
    now = time.monotonic()
    timed = [(c, c.clock) for c in calls.values() if c.clock is not None]  # clock narrowed
    due = min((clock + allowed(c) for c, clock in timed), default=now + first)
    ready, _ = ray.wait(list(calls), num_returns=1, timeout=max(0.0, due - now))
    for c, clock in [] if ready else timed:
        if (silent := time.monotonic() - clock) > allowed(c):
            kill(c.slot, silent)
    return calls[ready[0]] if ready else None


def close_generation(slots: list[Slot], generation: int) -> None:
    """first_to_finish: every started actor told that `generation`'s batch is full (its own
    concurrency group, beside the range it plays: ray_actor.Shell.close_generation). Not
    waited for: an actor that misses it plays its ranges out, its answers still due."""
    for slot in slots:
        if slot.started:
            with contextlib.suppress(Exception):
                slot.handle.close_generation.remote(generation)


def unplaced(slots: list[Slot], slot: Slot) -> list[Slot]:
    """The slots left when `slot`, a replacement that did not start within its deadline (no
    free CPU on a live node, or its build stuck), is dropped, as a lost node's actors are; its
    work goes to the others."""
    kill(slot)
    left = [s for s in slots if s is not slot]
    if not left:
        raise WorkerError(f"{slot.name} did not start in {slot.silent_for:.0f} s, no actor left")
    log.warning(
        "%s did not start in %.0f s (no free CPU on a live node?): dropped, its work dealt to "
        "the %d actor(s) left; placed again when CPUs return",
        slot.name,
        slot.silent_for or 0.0,
        len(left),
    )
    return left


def lost_node(
    slots: list[Slot], slot: Slot, dead: Slot, error: Exception, r: Recovery
) -> list[Slot]:
    """The slots left when `dead`'s node is lost: `slot` and the actors on that node dropped."""
    gone = [s for s in slots if s is slot or s.node == dead.node]
    for dropped in gone:
        kill(dropped)
    left = [s for s in slots if s not in gone]
    if not left:
        raise WorkerError(f"{error}; node {dead.ip} lost, and no actor is left") from None
    log.warning(
        f"node {dead.ip} lost with its {len(gone)} actor(s) ({error}); going on with "
        f"{len(left)} actor(s) on {len({s.node for s in left})} node(s); replicas placed again "
        f"when CPUs return (failure {r.failures} of at most {r.max_failures} this generation)"
    )
    return left
