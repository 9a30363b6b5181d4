"""The rounds of es_atari/core/backends/ray.py: one call to every actor at once and their
answers (a broadcast, a split, the two in one call to node pools, a checkpoint's call and the
restart point it moves), taken as they come with the deadline.

No round waits for an actor still starting (a replacement: its node may be gone, or have no
CPU for it) while one that has started can answer. A broadcast is queued behind its build and
replay instead, its answer checked against the others' once it has started (`Slot.unchecked`,
as its replay's), and a split or a checkpoint leaves it out: its node's gradient is computed
by the actors there, a node pool's by its own replicas, and its restart point stays where it
was (a longer replay, the same state). A replacement that does not start within its start's
deadline is dropped when the next map finds it (RayBackend._ready).
"""

from __future__ import annotations

import pickle
from typing import TYPE_CHECKING, Any

import ray

from es_atari.core.backends.base import WorkerDied, in_two_rounds
from es_atari.core.backends.ray_actor import dumps
from es_atari.core.backends.ray_slots import Slot, Unavailable
from es_atari.core.backends.recovery import Replayed

if TYPE_CHECKING:
    from es_atari.core.backends.ray import RayBackend


def to_all(
    backend: RayBackend,
    sends: dict[Slot, tuple[Any, ...]],
    size: int,
    retry: bool,
    phase: str,
    again: bool = True,
) -> list[Any]:
    """`call(*sends[slot])` on each slot at once (`again`: on a replacement of one that dies,
    else its answer is missing); the answers."""
    answers: dict[int, Any] = {}
    slot: Slot | None  # None: lost with its node, nothing to send again
    for i, (slot, args) in enumerate(sends.items()):
        backend._send(slot, "call", args, size, lo=i, hi=i + 1, phase=phase)
    while any(s.queue for s in backend._slots):
        if (call := backend._next()) is None:
            continue
        try:
            answers[call.lo] = backend._result(call, retry)
            continue
        except Unavailable:
            slot = call.slot
        except WorkerDied as e:
            slot = backend._lose(call.slot, e, 0)  # a broadcast's replays the ones before it
        if slot is not None and again:
            backend._send(slot, "call", call.args, size, lo=call.lo, hi=call.hi, phase=phase)
    return [answers[i] for i in sorted(answers)]


def starting(backend: RayBackend) -> list[Slot]:
    """The actors still starting, while one that has started can answer for them ([] else);
    one that died starting, or did not start in its deadline, is replaced or dropped first."""
    late: list[Slot] = []
    for slot in list(backend._slots):
        try:
            if not backend._ready(slot):
                late.append(slot)
        except WorkerDied as e:
            if (new := backend._lose(slot, e, 0)) is not None:
                late.append(new)
    return late if len(late) < len(backend._slots) else []


def defer(slots: list[Slot], method: str, args: tuple[Any, ...], answer: Any) -> None:
    """`method(*args)` queued on each actor still starting, behind its replay, and checked with
    it against `answer`, the others'."""
    message = dumps((method, *args))
    expected = Replayed(method, args, pickle.dumps(answer, protocol=pickle.HIGHEST_PROTOCOL))
    for slot in slots:
        slot.bytes += len(message)
        slot.unchecked.append((slot.handle.call.remote(message), expected))


def broadcast(backend: RayBackend, method: str, args: tuple[Any, ...]) -> list[Any]:
    message, late = dumps((method, *args)), starting(backend)
    sends = dict.fromkeys([s for s in backend._slots if s not in late], (ray.put(message),))
    answers = to_all(backend, sends, len(message), False, method)
    backend._recovery.broadcasted(method, args, answers[0])
    defer([s for s in late if s in backend._slots], method, args, answers[0])
    return answers


def split(backend: RayBackend, method: str, args: tuple[Any, ...]) -> list[Any]:
    """Actor i: part i of the started actors on its node (named by its id). Not replayed."""
    message, late = dumps((method, *args)), starting(backend)
    slots = [s for s in backend._slots if s not in late]
    payload, nodes = ray.put(message), [slot.node for slot in slots]
    sends = {
        slot: (payload, nodes[:i].count(slot.node), nodes.count(slot.node), slot.node)
        for i, slot in enumerate(slots)
    }
    return to_all(backend, sends, len(message), True, method)


def split_then_broadcast(
    backend: RayBackend, split: str, split_args: tuple[Any, ...], method: str, args: tuple[Any, ...]
) -> tuple[list[Any], list[Any], float]:
    """Node pools: one call to each for both (ray_actor.NodePool.split_then_broadcast),
    replayed, and deferred, as the broadcast alone (its replicas then compute the gradient
    themselves). Actors of one replica share their node's gradient file: two rounds."""
    if not backend._pooled:
        return in_two_rounds(backend, split, split_args, method, args)
    message, late = (
        dumps(("split_then_broadcast", split, split_args, method, args)),
        starting(backend),
    )
    sends = dict.fromkeys([s for s in backend._slots if s not in late], (ray.put(message),))
    answers = to_all(backend, sends, len(message), False, method)
    backend._recovery.broadcasted(method, args, answers[0][1])
    defer([s for s in late if s in backend._slots], method, args, answers[0][1])
    return [a[0] for a in answers], [a[1] for a in answers], 0.0


def call_first(backend: RayBackend, method: str, args: tuple[Any, ...]) -> Any:
    """The first started actor answers (a checkpoint); a node pool's replica 0 answers, and
    the other started pools are told after (their replacements restart from it)."""
    pooled = backend._pooled
    message = dumps(("call_first", method, *args) if pooled else (method, *args))
    while True:
        first = next((s for s in backend._slots if s.started), backend._slots[0])
        if answer := to_all(backend, {first: (message,)}, len(message), True, method, False):
            break  # else it died, or was lost with its node: ask the next started
    others = [s for s in backend._slots if s is not first and s.started]
    if pooled and others:
        told = dumps(("restart_from", method, *args))
        to_all(backend, dict.fromkeys(others, (told,)), len(told), True, "restart_from")
    return answer[0]
