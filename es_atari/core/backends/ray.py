"""Algorithm 2 on a Ray cluster: one worker (a Replica, with its own theta and Adam moments) per
Ray actor (Moritz et al. 2018, "Ray: A Distributed Framework for Emerging AI Applications",
OSDI; actors are stateful workers whose methods run one at a time, in the order a caller
submitted them). The cluster itself (joining it, the nodes and their set-up) is ray_cluster.py.

Per generation the driver deals each actor task descriptions, sends one broadcast (the returns) and
one split (the machine's share of the gradient), and gets back scalar results, pickled by hand so
that their bytes are counted as the pool's (Ray's own framing is not counted).

* `map` deals contiguous ranges of tasks, one Ray call each, up to IN_FLIGHT calls queued per
  actor so that an actor never waits a round trip for work, each range at most (tasks not dealt
  yet) / (CHUNKS x actors), down to single tasks at the tail (guided scheduling). Results are
  stored by task index: the update cannot tell how the tasks were dealt.
* `broadcast` and `split` (ray_rounds.py) put their message in the object store once and pass
  it by reference; their answers, like a range's, are taken as they come (`ray.wait` with the
  deadline), never by a blocking get per actor, and none waits for an actor still starting. A
  split numbers the actors of each node (its machine) 0..k-1; node pools take it with the tell.
* A deadline per call from the run's answers in its phase (task, start, split, tell,
  checkpoint: recovery.Deadline; n tasks' for a range of n): an actor silent past it is killed
  and counts dead; a replacement not started within it is dropped (ray_slots.unplaced).

An actor that dies (its process killed or out of memory) is replaced as a pool worker is
(es_atari/core/backends/recovery.py): Ray restarts nothing by itself (max_restarts=0), as a
restarted actor would come back at the seed's theta. The replacement's replay is queued right
behind its construction and its first task behind the replay (an actor runs its calls in order),
and its replayed answers are checked before any result of it is used. A lost node (its actors dead
at once) is one failure: its actors are dropped, their tasks dealt again, and the run goes on with
the nodes left, placing new actors when free CPUs return. A call to an actor unavailable for a
while (ActorUnavailableError) that leaves it as it was is sent again; a broadcast is not.
"""

from __future__ import annotations

import contextlib
import functools
import logging
import os
import pickle
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

# A Ray call with no Ray connected starts or joins one (ray/_private/auto_init_hook.py)
os.environ.setdefault("RAY_ENABLE_AUTO_CONNECT", "0")

import ray
from ray.exceptions import ActorUnavailableError, RayActorError, RayTaskError

from es_atari.core.backends import WorkerDied, WorkerError, ray_connect
from es_atari.core.backends import ray_cluster as cluster
from es_atari.core.backends import ray_rounds as rounds
from es_atari.core.backends.base import Full
from es_atari.core.backends.ray_actor import Shell, dumps, pooled
from es_atari.core.backends.ray_first import map_first
from es_atari.core.backends.ray_slots import Call as _Call
from es_atari.core.backends.ray_slots import Slot as _Slot
from es_atari.core.backends.ray_slots import Unavailable as _Unavailable
from es_atari.core.backends.ray_slots import allowed as _allowed
from es_atari.core.backends.ray_slots import kill as _kill
from es_atari.core.backends.ray_slots import lost_node as _lost_node
from es_atari.core.backends.ray_slots import next_call as _next_call
from es_atari.core.backends.ray_slots import start_allowed as _start_allowed
from es_atari.core.backends.ray_slots import unplaced as _unplaced
from es_atari.core.backends.recovery import Deadline, Recovery, Replacing, Restart
from es_atari.core.threads import THREAD_ENV

log = logging.getLogger("es_atari")

IN_FLIGHT = 2  # calls of a `map` queued per actor
CHUNKS = 4  # a range is at most (tasks not dealt yet) / (CHUNKS * actors)
CLOSE_S = 5.0  # how long close() waits for the actors to close their workers
BACKOFF_S = (0.1, 2.0)  # the first and the longest pause before an unavailable call goes again


class RayBackend(Replacing):
    """`workers` Ray actors (None: the cluster's CPUs / `cpus_per_worker`), on `address`."""

    def __init__(
        self,
        factory: Callable[[], Any],
        workers: int | None,
        *,
        address: str | None = None,
        cpus_per_worker: float = 1.0,
        node_setup: Callable[[], Any] | None = None,
        max_failures: int = 0,
        restart: Restart | None = None,
        deadline: Deadline | None = None,
        replicas_per_actor: int = 1,
        connect_timeout_s: float,
        placement: str,
    ) -> None:
        self._deadline, self._started_ray = deadline or Deadline(), False
        self._slots: list[_Slot] = []
        self._per_actor, self._pooled = replicas_per_actor, replicas_per_actor > 1
        self._node_setup, self._cpus = node_setup, cpus_per_worker * replicas_per_actor
        self._nodes: dict[str, Any] = {}  # node id -> its node_setup answer
        if self._pooled:  # each actor a node's pool, fed range after range (ray_actor)
            factory, restart = pooled(factory, restart, replicas_per_actor, max_failures, deadline)
        self._recovery = Recovery(factory, max_failures, restart)
        try:
            self._started_ray = ray_connect.connect(address, connect_timeout_s)
            self._asked = self._next_index = cluster.actor_count(
                workers, self._cpus, replicas_per_actor, placement
            )
            cluster.set_up(node_setup, cluster.live_nodes(), self._nodes, self._deadline.first)
            self._slots = [self._launch(i, factory) for i in range(self._asked)]
            for slot in list(self._slots):
                try:
                    self._settle(slot)
                except WorkerDied as e:
                    self._lose(slot, e, 0)
            cluster.say_placed([s.ip for s in self._slots], self._per_actor)
        except BaseException:
            self.close()
            raise

    @property
    def workers(self) -> int:
        """Replicas: an actor's, or its node pool's (busy_frac divides the episodes by it)."""
        return len(self._slots) * self._per_actor

    def _launch(self, index: int, first: Callable[[], Any] | None = None) -> _Slot:
        """An actor from `first`, or the restart factory with its replay queued behind it."""
        factory, replay = (first, []) if first else (self._recovery.factory(), self._recovery.calls)
        env = {"env_vars": dict.fromkeys(THREAD_ENV, "1")}  # 1 BLAS thread, before numpy loads
        once = {"max_restarts": 0, "max_task_retries": 0, "scheduling_strategy": "SPREAD"}
        remote = ray.remote(concurrency_groups={"control": 1})(Shell)  # type: ignore[call-overload]
        shell = remote.options(num_cpus=self._cpus, runtime_env=env, **once)
        # Any: Ray's handle type has no .remote without @ray.method (as _Slot.handle)
        actor: Any = shell.remote(factory)
        slot = _Slot(index, actor, actor.where.remote(), name=f"actor {index}")
        for call in replay:
            message = dumps((call.method, *call.args))
            slot.bytes += len(message)
            slot.unchecked.append((actor.call.remote(message), call))
        return slot

    def _settle(self, slot: _Slot) -> None:
        """Wait for one of the first actors to start (a replacement is not waited for)."""
        if not ray.wait([slot.where], timeout=self._deadline.first)[0]:
            raise WorkerError(
                f"{slot.name} did not start in {self._deadline.first:g} s "
                "(backend.deadline_first_s)"
            )
        self._started(slot)

    def _ready(self, slot: _Slot) -> bool:
        """Whether the actor has started (without waiting): a starting one is dealt no tasks,
        so the others' work does not queue behind its construction and replay."""
        if not slot.started and ray.wait([slot.where], timeout=0)[0]:
            self._started(slot)
        if not slot.started and slot.after is not None:  # a replacement: its start's deadline
            waited = time.monotonic() - slot.launched
            if waited > _start_allowed(self._deadline):
                _kill(slot, waited)
                raise WorkerDied(f"{slot.name} did not start in {waited:.0f} s")
        return slot.started

    def _started(self, slot: _Slot) -> None:
        """Its node and pid, once built; its node is set up before any result of it is used."""
        if slot.started:
            return
        try:
            node, ip, pid, failed = ray.get(slot.where)
        except (RayActorError, RayTaskError) as e:
            raise self._error(slot, e) from None
        slot.name, slot.node, slot.ip = f"actor {slot.index} (pid {pid} on {ip})", node, ip
        if failed:
            raise cluster.unbuilt(ip, slot.name, failed)
        cluster.set_up(self._node_setup, [(node, ip)], self._nodes, self._deadline.first)
        log.info("%s started: node %s", slot.name, node[:12])
        self._deadline.timed(time.monotonic() - slot.launched, "start")
        slot.started = True

    def _error(self, slot: _Slot, e: Exception) -> WorkerError:
        return cluster.error_of(slot.name, slot.silent_for, e)

    def _send(self, slot: _Slot, method: str, args: tuple[Any, ...], size: int, **kw: Any) -> None:
        slot.bytes += size
        call = _Call(slot, getattr(slot.handle, method).remote(*args), args, **kw)
        call.clock = None if slot.queue else time.monotonic()
        call.timed = slot.started and not slot.unchecked
        slot.queue.append(call)

    def _next(self) -> _Call | None:
        """The first call in flight to end; None past the nearest deadline (then overdue)."""
        more = self._per_actor if self._pooled else 0
        allowed = functools.partial(_allowed, self._deadline, more)
        return _next_call(self._slots, allowed, self._deadline.first)

    def _result(self, call: _Call, retry: bool) -> Any:
        """The ended `call`'s answer, once its actor's replay checks out. ActorUnavailableError:
        "the task may or may not have been executed" (ray/exceptions.py; Ray never runs it twice
        at max_task_retries=0, ray-project/ray#44212): a call that leaves the worker as it was
        (`retry`: a range, a split, a call) goes again after a back-off, up to the deadline; a
        broadcast or replay changes it (a tell twice is another theta): taken for dead."""
        slot, now = call.slot, time.monotonic()
        slot.queue.remove(call)
        if slot.queue and slot.queue[0].clock is None:
            slot.queue[0].clock = now
        try:
            self._started(slot)  # built before it ran `call`
            while slot.unchecked:
                data = ray.get(slot.unchecked[0][0])  # done: it ran before `call`
                slot.bytes += len(data)
                self._recovery.check(slot.name, slot.unchecked.pop(0)[1], pickle.loads(data))
            data = ray.get(call.ref)  # ready: _next waited for it
        except (RayActorError, RayTaskError) as e:
            if isinstance(e, ActorUnavailableError) and retry and not slot.unchecked:
                since = slot.unavailable = slot.unavailable or now
                if slot.silent_for is None and now - since <= self._deadline.seconds(call.phase):
                    time.sleep(min(BACKOFF_S[1], max(BACKOFF_S[0], 2 * (now - since))))
                    raise _Unavailable from None
                _kill(slot, slot.silent_for or now - since)
            raise self._error(slot, e) from None
        if call.clock is not None and call.timed and call.hi > call.lo:  # not a build, replay
            self._deadline.timed((now - call.clock) / (call.hi - call.lo), call.phase)
        slot.bytes, slot.unavailable = slot.bytes + len(data), None
        return pickle.loads(data)

    def _lose(self, slot: _Slot, error: WorkerDied, lost_tasks: int) -> _Slot | None:
        """A replacement for the dead actor of `slot`, started but not waited for (the others
        go on meanwhile); None: its node is gone (ray_slots.lost_node)."""
        dead = slot if slot.started or slot.after is None else slot.after
        if slot is not dead and not cluster.alive(dead.node):
            # placed on the lost node: counted already
            self._slots = _lost_node(self._slots, slot, dead, error, self._recovery)
            return None
        if not slot.started and slot.after is not None and slot.silent_for is not None:
            self._slots = _unplaced(self._slots, slot)  # not up in its deadline: counted already
            return None
        self._recovery.lost(error)  # raises past the budget
        _kill(slot)
        if slot.node and not cluster.alive(slot.node):
            self._slots = _lost_node(self._slots, slot, slot, error, self._recovery)
            return None
        new = self._launch(slot.index)
        new.bytes, new.after = new.bytes + slot.bytes, dead  # the slot's traffic, all of it
        self._slots[self._slots.index(slot)] = new
        self._recovery.announce(error, lost_tasks, new.name)
        return new

    def _grow(self) -> None:
        """New actors, replaying, for those lost with their nodes, as far as free CPUs allow."""
        short = self._asked - len(self._slots)
        free = ray.available_resources().get("CPU", 0.0) if short > 0 else 0.0
        for _ in range(min(short, int(free // self._cpus))):
            slot, self._next_index = self._launch(self._next_index), self._next_index + 1
            self._slots.append(slot)
            log.warning("%s joined, replaying: %d actor(s) now", slot.name, len(self._slots))

    def map(self, tasks: Sequence[Any], full: Full | None = None) -> list[Any]:
        self._grow()
        if full is not None:  # first_to_finish: results counted as they end (ray_first.py)
            return map_first(self, tasks, full)
        results: list[Any] = [None] * len(tasks)
        todo = deque([(0, len(tasks))] if tasks else [])  # ranges to deal; a lost one first
        while True:
            for slot in list(self._slots):
                try:
                    if slot not in self._slots or not self._ready(slot):
                        continue
                except WorkerDied as e:  # it died while it was starting
                    self._lose(slot, e, 0)
                    continue
                self._deal(slot, tasks, todo)
            if not any(slot.queue for slot in self._slots):
                if not todo:
                    return results
                self._await_start()  # every actor left is starting
                continue
            if (call := self._next()) is None:
                continue
            try:  # a node pool's feed is not sent again: the pool may hold its range
                answer, failed, said = self._result(call, retry=not self._pooled)
                results[call.lo : call.hi] = answer or []
                self._recovery.failures += failed  # a node pool's, replaced there
                for line in said:
                    log.warning("%s: %s", call.slot.name, line)
            except _Unavailable:
                todo.appendleft((call.lo, call.hi))
            except WorkerDied as e:
                before, dead = list(self._slots), call.slot
                held = [(c.lo, c.hi) for c in [call, *dead.queue]] + [dead.fed or (0, 0)]
                self._lose(dead, e, sum(hi - lo for lo, hi in held))
                gone = [s for s in before if s not in self._slots]  # its node's too
                lost = [(call.lo, call.hi), *((c.lo, c.hi) for g in gone for c in g.queue)]
                lost += [g.fed for g in gone if g.fed]  # what a node pool held, unanswered
                todo.extendleft(sorted({r for r in lost if r[1] > r[0]}, reverse=True))

    def _deal(self, slot: _Slot, tasks: Sequence[Any], todo: deque[tuple[int, int]]) -> None:
        """Ranges for `slot` from `todo`, up to IN_FLIGHT calls queued: at most (tasks not dealt
        yet) / (CHUNKS x actors) each, a node pool's at least a task per replica. A node pool is
        fed pipelined (ray_actor.NodePool.feed): a call brings a range and answers the one its
        slot was sent before (`fed`), and once nothing is left to deal a last call answers it."""
        while len(slot.queue) < IN_FLIGHT and (todo or slot.fed):
            lo = hi = 0
            if todo:
                lo, hi = todo.popleft()
                left = hi - lo + sum(b - a for a, b in todo)
                size = max(self._per_actor, left // (CHUNKS * len(self._slots)))
                if hi - lo > size:
                    todo.appendleft((lo + size, hi))
                    hi = lo + size
            message = dumps(list(tasks[lo:hi]))
            if self._pooled:  # the call answers the range fed before, and brings this one
                (lo, hi), slot.fed = slot.fed or (0, 0), ((lo, hi) if hi > lo else None)
            self._send(slot, "run_chunk", (message,), len(message), lo=lo, hi=hi)

    def _await_start(self) -> None:
        starting = [slot.where for slot in self._slots if not slot.started]
        if not ray.wait(starting, num_returns=1, timeout=self._deadline.first)[0]:
            raise WorkerError(
                f"no actor started in {self._deadline.first:g} s (backend.deadline_first_s)"
            )

    def broadcast(self, method: str, *args: Any) -> list[Any]:
        return rounds.broadcast(self, method, args)

    def split(self, method: str, *args: Any) -> list[Any]:
        return rounds.split(self, method, args)

    def split_then_broadcast(
        self, split: str, split_args: tuple[Any, ...], method: str, args: tuple[Any, ...]
    ) -> tuple[list[Any], list[Any], float]:
        return rounds.split_then_broadcast(self, split, split_args, method, args)

    def _call_first(self, method: str, args: tuple[Any, ...]) -> Any:
        return rounds.call_first(self, method, args)

    def _channels(self) -> list[Any]:
        return self._slots

    def close(self) -> None:
        if not ray.is_initialized():  # never connected: a Ray call here would start one
            return
        with contextlib.suppress(Exception):  # let each close its worker (its /dev/shm file)
            closing = [s.handle.close.remote() for s in self._slots if s.started]
            ray.wait(closing, num_returns=len(closing), timeout=CLOSE_S)
        for slot in self._slots:
            _kill(slot)
        if self._started_ray:
            ray_connect.shutdown()
            self._started_ray = False
