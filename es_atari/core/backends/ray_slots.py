"""The driver's record of each Ray actor of es_atari/core/backends/ray.py (a slot: its handle,
node, calls in flight and replay) and of each call it sent (what, to time it by, to send again)."""

from __future__ import annotations

import contextlib
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import ray

from es_atari.core.backends.recovery import Replayed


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
