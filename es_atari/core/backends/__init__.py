"""Pools of workers that play episodes. They move tasks and scalars, never parameters.

Every pool of episodes in the project (training, the Table 2 evaluation, the benchmark, the
experiments) uses one interface. A backend is built from a `factory`, a picklable callable that
builds one worker object in whatever process the backend puts it (a Replica for training); the
worker's `run(task)` plays one task. Then:

    map(tasks)                 -> one result per task, in task order; tasks are dealt one at a
                                  time to whichever worker is free, so a worker with short
                                  episodes takes more of them
    broadcast(method, *args)   -> every worker's answer to worker.method(*args), in worker order
                                  (Algorithm 2's tell: each replica applies the update itself)
    split(method, *args)       -> every worker's answer to worker.method(*args, part, parts,
                                  machine), in worker order: the `parts` workers of one machine
                                  are numbered `part` 0..parts-1 and share the name `machine`,
                                  so that they can divide work the machine needs once (the
                                  update's gradient: es_atari/core/shared_gradient.py)
    call(method, *args)        -> worker 0's answer (it writes a checkpoint, or the final theta)
    traffic_bytes()            -> bytes each worker sent and received since the last call
    failures()                 -> workers lost (and replaced) since the last call
    close()

`serial` runs one worker in this process (the reference every other backend matches bit for
bit); `pool` runs one worker per process on this machine; `ray` runs one worker per Ray actor,
on the nodes of a Ray cluster.

A `split` is not replayed to a replacement (what it computes is shared by the workers of a
machine, not kept by one): a worker that dies during one has its part done by its replacement.
A worker that dies (pool, ray) is replaced and its unfinished tasks are dealt again, up to
`max_failures` deaths between two `failures()` calls (es_atari/core/backends/recovery.py): a
replacement is built by the current restart factory (`restart` may set a new one after a
`call`: training's is "from the newest checkpoint") and replays the broadcasts made since.
`node_setup`, a picklable callable, runs once on every Ray node before a worker uses it there
(pool and serial share the driver's machine, which the driver checks itself); it raises to
refuse the node (training's builds or finds the noise table and checks it against the
driver's checksum).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from es_atari.core.backends.recovery import Deadline

from es_atari.core.backends.base import (
    Backend,
    CapacityError,
    NodeRefused,
    RemoteReplica,
    StoppedAtStart,
    WorkerDied,
    WorkerError,
)

__all__ = [
    "BACKENDS",
    "Backend",
    "CapacityError",
    "NodeRefused",
    "RemoteReplica",
    "StoppedAtStart",
    "WorkerDied",
    "WorkerError",
]

BACKENDS = ("serial", "pool", "ray")


def make_backend(
    name: str,
    factory: Callable[[], Any],
    workers: int | None,
    *,
    max_failures: int = 0,
    restart: Callable[[str, tuple[Any, ...]], Callable[[], Callable[[], Any]] | None] | None = None,
    node_setup: Callable[[], Any] | None = None,
    address: str | None = None,
    cpus_per_worker: float = 1.0,
    deadline: Deadline | None = None,
    replicas_per_actor: int = 1,
    connect_timeout_s: float | None = None,
    placement: str | None = None,
) -> Backend:
    """`workers`: how many (ray: None is the cluster's CPUs / cpus_per_worker). max_failures 0
    stops at the first death, as a backend without recovery does."""
    if name == "serial":
        from es_atari.core.backends.serial import SerialBackend

        return SerialBackend(factory)
    if name == "pool":
        from es_atari.core.backends.pool import PoolBackend

        return PoolBackend(factory, workers, max_failures, restart, deadline)
    if name == "ray":
        from es_atari.core.backends.ray import RayBackend

        placed: dict[str, Any] = {
            "address": address,
            "cpus_per_worker": cpus_per_worker,
            "node_setup": node_setup,
        }
        from es_atari.core.confdir import option

        ray_yaml = option("backend", "ray")  # what a tool that names neither gets
        placed.update(replicas_per_actor=replicas_per_actor, placement=placement)
        placed["placement"] = placement or ray_yaml["placement"]
        placed["connect_timeout_s"] = connect_timeout_s or ray_yaml["connect_timeout_s"]
        recovered: dict[str, Any] = {
            "max_failures": max_failures,
            "restart": restart,
            "deadline": deadline,
        }
        return RayBackend(factory, workers, **placed, **recovered)
    raise ValueError(f"backend={name!r}; valid: {', '.join(BACKENDS)}")


def close_worker(worker: object) -> None:
    """`worker.close()`, where it has one (a replica's environment and gradient file)."""
    if callable(close := getattr(worker, "close", None)):
        close()


def remote_method(worker: object, method: str) -> Callable[..., Any]:
    """`worker.method`, if it is a public method; a message naming anything else is an error
    (a misspelt method must not be silently ignored while the driver waits for an answer)."""
    found = getattr(worker, method, None) if not method.startswith("_") else None
    if not callable(found):
        raise AttributeError(f"{type(worker).__name__} has no method {method!r}")
    return found
