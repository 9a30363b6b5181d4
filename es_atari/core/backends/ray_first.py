"""A first_to_finish map on the Ray backend (es_atari/core/batches.py; `RayBackend.map` with
`full`): results counted as they end, not a range at a time.

Each actor is kept topped up with `HELD` tasks per replica, dealt in member order from the
front of what is left (tasks of a lost actor first), each call carrying (index, task) pairs:
a node pool answers a call as soon as any task it holds has been played, with every (index,
result) since its last answer (ray_actor.NodePool.feed_first), so the driver's count of the
batch is a round trip behind, never a range's slowest episode. Once `full` says the batch is
full, nothing more is dealt and every actor is told (ray_slots.close_generation): its replicas'
episodes are cut, and the map ends when every actor has answered for every task it held.

The calls' times are not the tasks' (an answer comes with the first task to end), so none is
timed for the deadlines; a call may take the deadline of a range of `HELD` tasks a replica.
An actor that dies or is lost costs the tasks it held, dealt again first, as `map`'s ranges.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from es_atari.core.backends.base import Full, WorkerDied
from es_atari.core.backends.ray_actor import dumps
from es_atari.core.backends.ray_slots import Slot, Unavailable, close_generation

if TYPE_CHECKING:
    from es_atari.core.backends.ray import RayBackend

log = logging.getLogger("es_atari")

HELD = 2  # tasks a replica may hold: one playing, one waiting, so it never waits a round trip


def map_first(backend: RayBackend, tasks: Sequence[Any], full: Full) -> list[Any]:
    results: list[Any] = [None] * len(tasks)
    todo: deque[int] = deque()  # lost tasks, dealt again first
    state = {"next": 0, "cutting": False}
    held: dict[Slot, set[int]] = {}
    per_slot = HELD * backend._per_actor

    def take(k: int) -> list[int]:
        ids = [todo.popleft() for _ in range(min(k, len(todo)))]
        while len(ids) < k and state["next"] < len(tasks):
            ids.append(state["next"])
            state["next"] += 1
        return ids

    def send(slot: Slot) -> None:
        mine = held.setdefault(slot, set())
        if slot.queue or (state["cutting"] and not mine):
            return
        ids = [] if state["cutting"] else take(per_slot - len(mine))
        if not ids and not mine:
            return
        mine.update(ids)
        message = dumps([(i, tasks[i]) for i in ids])
        backend._send(slot, "run_first", (message,), len(message), lo=0, hi=HELD)
        slot.queue[-1].timed = False  # its answer comes with the first task to end

    while True:
        for slot in list(backend._slots):
            try:
                if slot in backend._slots and backend._ready(slot):
                    send(slot)
            except WorkerDied as e:  # it died while it was starting
                backend._lose(slot, e, 0)
        if not any(slot.queue for slot in backend._slots):
            left = todo or state["next"] < len(tasks)
            if state["cutting"] or not left:
                return results
            backend._await_start()  # every actor left is starting
            continue
        if (call := backend._next()) is None:
            continue
        slot = call.slot
        try:
            answer, failed, said = backend._result(call, retry=False)
        except (Unavailable, WorkerDied) as e:
            lost = held.pop(slot, set())
            error = e if isinstance(e, WorkerDied) else WorkerDied(f"{slot.name} unavailable")
            before = list(backend._slots)
            backend._lose(slot, error, len(lost))
            for gone in (s for s in before if s not in backend._slots and s is not slot):
                lost |= held.pop(gone, set())  # its node's other actors, lost with it
            todo.extendleft(sorted(lost, reverse=True))
            continue
        backend._recovery.failures += failed  # a node pool's, replaced there
        for line in said:
            log.warning("%s: %s", slot.name, line)
        for i, result in answer:
            held[slot].discard(i)
            results[i] = result
            if not state["cutting"] and full(i, result):
                state["cutting"] = True  # nothing more dealt; what plays is cut on every node
                todo.clear()
                close_generation(backend._slots, tasks[i].generation)
