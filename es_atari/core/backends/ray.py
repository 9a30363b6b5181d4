"""Algorithm 2 on a Ray cluster: one worker (a Replica, with its own theta and Adam moments) per
Ray actor (Moritz et al. 2018, "Ray: A Distributed Framework for Emerging AI Applications",
OSDI; actors are stateful workers whose methods run one at a time, in the order a caller
submitted them).

Per generation the driver sends each actor task descriptions and one broadcast (the returns),
and gets back scalar results: the same messages as the process pool, pickled by hand so that
their bytes are counted the same way (Ray's own framing, a few hundred bytes per call, is not
counted, as the pool does not count the pipe's). Small arguments and results travel inside
Ray's task messages, never through the object store.

The noise table is never shipped from the driver: before any actor uses a node, `node_setup`
(training's: es_atari/core/noise.py verify_table with the driver's checksum) runs once on that node,
pinned to it, and builds or finds the memory-mapped table in the node's cache and checks it;
every actor on the node then maps that one file. A node that joins later is set up before its
first actor's results are used.

An actor that dies (its process killed or out of memory, or its node gone) is replaced as a pool
worker is (es_atari/core/backends/recovery.py): Ray restarts nothing by itself (max_restarts=0),
as a restarted actor would come back at the seed's theta. The replacement's replay is submitted
right behind its construction and its first task behind the replay (an actor runs its calls in
order), and its replayed answers are checked before any result of it is used.
"""

from __future__ import annotations

import contextlib
import logging
import os
import pickle
import re
import signal
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import ray
from ray.exceptions import GetTimeoutError, RayActorError, RayTaskError
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

from es_atari.core.backends import CapacityError, WorkerDied, WorkerError, remote_method
from es_atari.core.backends.recovery import Deadline, Recovery, Replacing, Replayed, Restart
from es_atari.core.threads import THREAD_ENV, pin_threads

log = logging.getLogger("es_atari")

START_TIMEOUT_S = 600.0  # an actor that has not started by then (no free CPU?) is an error


def _dumps(obj: object) -> bytes:
    return pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)


class _Shell:
    """What runs in an actor's process: one worker built by the factory."""

    def __init__(self, factory: Callable[[], Any]) -> None:
        # Slurm's warning before a time limit or preemption reaches every process of the job;
        # the driver checkpoints, an actor must not die of it (as a pool worker does not)
        signal.signal(signal.SIGUSR2, signal.SIG_IGN)
        pin_threads()
        self.worker = factory()

    def where(self) -> tuple[str, str, int]:
        context = ray.get_runtime_context()
        return context.get_node_id(), ray.util.get_node_ip_address(), os.getpid()

    def run(self, task: bytes) -> bytes:
        return _dumps(self.worker.run(pickle.loads(task)))

    def call(self, message: bytes) -> bytes:
        method, *args = pickle.loads(message)
        return _dumps(remote_method(self.worker, method)(*args))


def _on_node(setup: Callable[[], Any]) -> Any:
    return setup()


@dataclass
class _Slot:
    index: int
    handle: Any
    name: str = ""
    node: str = ""
    bytes: int = 0
    unchecked: list[tuple[Any, Replayed]] = field(default_factory=list)  # replayed, not yet read
    silent_for: float | None = None  # set when it was killed for its silence


class RayBackend(Replacing):
    """`workers` Ray actors (None: the cluster's CPUs / `cpus_per_worker`), each building its
    worker from `factory`, on a cluster it joins (`address`) or a local one it starts; every
    node runs `node_setup` before its first actor (the noise table, checked)."""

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
    ) -> None:
        self._deadline = deadline or Deadline()
        self._started_ray = False
        self._slots: list[_Slot] = []
        self._node_setup = node_setup
        self._nodes: dict[str, Any] = {}  # node id -> its node_setup answer
        self._cpus = cpus_per_worker
        self._recovery = Recovery(factory, max_failures, restart)
        try:
            self._connect(address)
            self.workers = self._count(workers)
            self._setup_nodes(
                [
                    (node["NodeID"], node["NodeManagerAddress"])
                    for node in ray.nodes()
                    if node["Alive"] and node["Resources"].get("CPU", 0) > 0
                ]
            )
            self._slots = [self._launch(i, factory, ()) for i in range(self.workers)]
            for index, slot in enumerate(self._slots):
                try:
                    self._settle(slot)
                except WorkerDied as e:
                    self._replace(index, e, 0)
        except BaseException:
            self.close()
            raise

    # -- the cluster ------------------------------------------------------------------------

    def _connect(self, address: str | None) -> None:
        if ray.is_initialized():  # inside a Ray job already (a sweep job on the cluster)
            return
        os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")  # no reporting from runs
        # Actors' own output (the emulator's banner, per actor) stays in Ray's session logs;
        # their errors reach the driver as exceptions, in one line.
        kwargs: dict[str, Any] = {"logging_level": logging.WARNING, "log_to_driver": False}
        from es_atari.core.rundir import signal_handlers_kept

        with signal_handlers_kept():  # ray.init takes SIGINT and SIGTERM for itself
            if address is None:  # "local": a new instance, never a cluster found on the machine
                ray.init(address="local", include_dashboard=False, **kwargs)
            else:
                ray.init(address=address, **kwargs)
        self._started_ray = True

    def _count(self, workers: int | None) -> int:
        cpus = ray.cluster_resources().get("CPU", 0.0)
        count = int(cpus // self._cpus) if workers is None else workers
        if count < 1 or count * self._cpus > cpus:
            fits = int(cpus // self._cpus)
            valid = (
                f"backend.actors <= {fits}"
                if fits >= 1
                else f"backend.cpus_per_actor <= {cpus:g} (no actor of {self._cpus:g} CPUs fits)"
            )
            raise CapacityError(
                f"{count} actor(s) of backend.cpus_per_actor={self._cpus} CPU(s) do not fit the "
                f"Ray cluster's {cpus:g} CPUs; valid: {valid}"
            )
        return count

    def _setup_nodes(self, nodes: list[tuple[str, str]]) -> None:
        """Run node_setup on each (node id, ip) not set up yet, pinned to it, on all of them at
        once (a table built on 80 nodes takes one build's time, not 80); a node it refuses, or
        whose answer differs from the others', stops the backend."""
        if self._node_setup is None:
            return
        task = ray.remote(_on_node)
        pending = [
            (
                node_id,
                ip,
                task.options(
                    num_cpus=0, max_retries=0, scheduling_strategy=_pinned(node_id)
                ).remote(self._node_setup),
            )
            for node_id, ip in nodes
            if node_id not in self._nodes
        ]
        for node_id, ip, ref in pending:
            try:
                answer = ray.get(ref, timeout=START_TIMEOUT_S)
            except RayTaskError as e:
                refusal = str(e.cause or e).splitlines()[0]  # node_setup's own one-line message
                raise WorkerError(f"node {ip}: {refusal}", str(e)) from None
            if self._nodes and answer not in self._nodes.values():
                raise WorkerError(f"node {ip} disagrees with the others on its set-up: {answer!r}")
            self._nodes[node_id] = answer

    # -- actors -----------------------------------------------------------------------------

    def _launch(self, index: int, factory: Callable[[], Any], replay: Sequence[Replayed]) -> _Slot:
        """Start an actor; queue its replay behind its construction (Ray keeps their order)."""
        actor = ray.remote(_Shell).options(
            num_cpus=self._cpus,
            max_restarts=0,
            max_task_retries=0,
            scheduling_strategy="SPREAD",
            # one BLAS/OpenMP thread, as a pool worker: set before the actor's numpy loads
            runtime_env={"env_vars": dict.fromkeys(THREAD_ENV, "1")},
        )
        slot = _Slot(index, actor.remote(factory), name=f"actor {index}")
        for call in replay:
            message = _dumps((call.method, *call.args))
            slot.bytes += len(message)
            slot.unchecked.append((slot.handle.call.remote(message), call))
        return slot

    def _settle(self, slot: _Slot) -> None:
        """Wait until the actor has started; its node must be set up before it is used."""
        try:
            node, ip, pid = ray.get(slot.handle.where.remote(), timeout=START_TIMEOUT_S)
        except GetTimeoutError:
            raise WorkerError(
                f"{slot.name} did not start within {START_TIMEOUT_S:.0f} s (no free CPU in the "
                "Ray cluster?)"
            ) from None
        except (RayActorError, RayTaskError) as e:
            raise self._error(slot, e) from None
        slot.name, slot.node = f"actor {slot.index} (pid {pid} on {ip})", node
        self._setup_nodes([(node, ip)])

    def _error(self, slot: _Slot, e: Exception) -> WorkerError:
        if slot.silent_for is not None:
            return WorkerDied(
                f"{slot.name} was silent for {slot.silent_for:.0f} s (past the deadline, "
                "backend.deadline_s): killed as hung"
            )
        if isinstance(e, RayActorError) and not e.actor_init_failed:
            return WorkerDied(f"{slot.name} died: {_death(e)}")
        cause = e.cause if isinstance(e, RayTaskError) else e
        return WorkerError(f"{slot.name} failed: {_summary(cause)}", str(e))

    def _silenced(self, slot: _Slot, seconds: float) -> None:
        """An actor silent past its deadline: killed, so that what it owes fails as a death."""
        slot.silent_for = seconds
        with contextlib.suppress(Exception):
            ray.kill(slot.handle, no_restart=True)

    def _get(self, slot: _Slot, ref: Any) -> Any:
        deadline = self._deadline.seconds()
        try:
            return ray.get(ref, timeout=deadline)
        except GetTimeoutError:
            self._silenced(slot, deadline)
            return ray.get(ref)  # the kill makes it fail at once

    def _result(self, slot: _Slot, ref: Any) -> Any:
        """An answer of the actor in `slot`, after checking what it replayed."""
        try:
            while slot.unchecked:
                replayed, call = slot.unchecked[0]
                data = self._get(slot, replayed)
                slot.bytes += len(data)
                self._recovery.check(slot.name, call, pickle.loads(data))
                slot.unchecked.pop(0)
            data = self._get(slot, ref)
        except (RayActorError, RayTaskError) as e:
            raise self._error(slot, e) from None
        slot.bytes += len(data)
        return pickle.loads(data)

    def _submit(self, slot: _Slot, method: str, message: bytes) -> Any:
        slot.bytes += len(message)
        return getattr(slot.handle, method).remote(message)

    def _replace(self, index: int, error: WorkerDied, lost_tasks: int) -> None:
        """A new actor in slot `index`, from the restart factory, its replay queued; again if
        it dies before it has started."""
        while True:
            self._recovery.lost(error)  # raises past the budget
            old = self._slots[index]
            with contextlib.suppress(Exception):
                ray.kill(old.handle, no_restart=True)
            new = self._launch(index, self._recovery.factory(), self._recovery.calls)
            new.bytes += old.bytes  # the slot's traffic, whoever carried it
            self._slots[index] = new
            try:
                self._settle(new)
            except WorkerDied as e:
                error, lost_tasks = e, 0
                continue
            self._recovery.announce(error, lost_tasks, new.name)
            return

    def _exchange(self, index: int, method: str, message: bytes) -> Any:
        while True:
            slot = self._slots[index]
            try:
                return self._result(slot, self._submit(slot, method, message))
            except WorkerDied as e:
                self._replace(index, e, 0)

    # -- the interface ----------------------------------------------------------------------

    def map(self, tasks: Sequence[Any]) -> list[Any]:
        results: list[Any] = [None] * len(tasks)
        pending = deque(enumerate(tasks))
        inflight: dict[Any, tuple[int, int]] = {}  # ref -> (slot, task index)
        sent: dict[Any, float] = {}  # ref -> when it was submitted

        def deal(index: int) -> None:
            if pending:
                i, task = pending.popleft()
                ref = self._submit(self._slots[index], "run", _dumps(task))
                inflight[ref], sent[ref] = (index, i), time.monotonic()

        for index in range(self.workers):
            deal(index)
        while inflight:
            deadline = self._deadline.seconds()
            due = min(sent[r] for r in inflight) + deadline
            ready, _ = ray.wait(
                list(inflight), num_returns=1, timeout=max(0.0, due - time.monotonic())
            )
            if not ready:  # an actor silent past its deadline: killed, read as dead next
                for r, (index, _) in inflight.items():
                    if time.monotonic() - sent[r] > deadline:
                        self._silenced(self._slots[index], time.monotonic() - sent[r])
                continue
            [ref] = ready
            index, i = inflight.pop(ref)
            try:
                results[i] = self._result(self._slots[index], ref)
                self._deadline.timed(time.monotonic() - sent.pop(ref))
            except WorkerDied as e:
                pending.appendleft((i, tasks[i]))  # dealt again, first
                self._replace(index, e, 1)
            deal(index)
        return results

    def broadcast(self, method: str, *args: Any) -> list[Any]:
        message = _dumps((method, *args))
        refs = [self._submit(slot, "call", message) for slot in self._slots]
        answers = []
        for index, ref in enumerate(refs):
            try:
                answers.append(self._result(self._slots[index], ref))
            except WorkerDied as e:
                self._replace(index, e, 0)  # replays the broadcasts before this one
                answers.append(self._exchange(index, "call", message))
        self._recovery.broadcasted(method, args, answers[0])
        return answers

    def _call_first(self, method: str, args: tuple[Any, ...]) -> Any:
        return self._exchange(0, "call", _dumps((method, *args)))

    def _channels(self) -> list[Any]:
        return self._slots

    def close(self) -> None:
        for slot in self._slots:
            with contextlib.suppress(Exception):
                ray.kill(slot.handle, no_restart=True)
        self._slots = []
        if self._started_ray:
            ray.shutdown()
            self._started_ray = False


def _pinned(node_id: str) -> NodeAffinitySchedulingStrategy:
    return NodeAffinitySchedulingStrategy(node_id, soft=False)


def _summary(cause: BaseException | None) -> str:
    return f"{type(cause).__name__}: {cause}".splitlines()[0]


def _death(e: RayActorError) -> str:
    """Ray's account of a death, in one line: why, with the exit type and detail it gives."""
    text = " ".join(str(e).split())
    why = re.search(r"The actor is dead because (.+?)\.", text)
    kind = re.search(r"Worker exit type: (\S+)", text)
    detail = re.search(r"Worker exit detail: (.+?\.)", text)
    out = why.group(1) if why else text[:160]
    if kind:
        out += f" ({kind.group(1)}" + (f": {detail.group(1)}" if detail else "") + ")"
    return out
