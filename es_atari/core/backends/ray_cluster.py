"""The Ray cluster as es_atari/core/backends/ray.py sees it: the actors its nodes have room
for, the nodes (checked and set up once each, alive or lost), and Ray's death messages in one
line. Joining it is ray_connect.py's; what runs on it, and what happens when part of it goes,
is ray.py's.

Every node is checked before its first actor is used: its versions of Python, es-atari,
numpy, Ray, ale-py, gymnasium and mujoco must be the driver's (es_atari/core/versions.py;
"Ray does not support running different versions of Ray on the same cluster": Ray's docs,
"Launching an On-Premise Cluster"), or it is refused in one line naming it and both versions.

The noise table is never shipped from the driver: before any actor uses a node, `node_setup`
(training's: es_atari/core/noise.py verify_table with the driver's checksum) runs once on that
node, pinned to it, and builds or finds the memory-mapped table in the node's cache and checks
it; every actor on the node then maps that one file. A node that joins later is set up before
its first actor's results are used.
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Callable
from typing import Any

import ray
from ray.exceptions import (
    ActorUnavailableError,
    GetTimeoutError,
    RayActorError,
    RayError,
    RayTaskError,
)
from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

from es_atari.core.backends import CapacityError, NodeRefused, WorkerDied, WorkerError
from es_atari.core.versions import cluster_versions, differences

log = logging.getLogger("es_atari")

START_TIMEOUT_S = 600.0  # a node set-up not done by then is an error (backend.deadline_first_s)


def _label(nodes: list[tuple[str, str, float]]) -> list[str]:
    """Each node by its ip, and its id's start where two share an ip (one machine's nodes)."""
    ips = [ip for _, ip, _ in nodes]
    return [ip if ips.count(ip) == 1 else f"{ip} ({node[:8]})" for node, ip, _ in nodes]


def actor_count(
    workers: int | None, cpus_per_worker: float, replicas_per_actor: int = 1, placement: str = "fit"
) -> int:
    """`workers` actors (None: as many as the nodes hold, each node's CPUs counted apart: an
    actor's CPUs are on one node), if they fit; `placement` "fit" takes what fits with a line
    naming the CPUs left idle, "all" refuses a cluster whose CPUs would not all be used."""
    nodes = node_cpus()
    labels, cpus = _label(nodes), cpus_per_worker
    holds = [int(c // cpus) for _, _, c in nodes]
    fits, total = sum(holds), sum(c for _, _, c in nodes)
    listing = ", ".join(
        f"{lab}: {c:g} CPU(s)" for lab, (_, _, c) in zip(labels, nodes, strict=True)
    )
    listing = listing or "no node with CPUs"
    size = f"backend.cpus_per_actor={cpus:g} CPU(s)"
    if replicas_per_actor > 1:
        each = f"backend.cpus_per_actor={cpus / replicas_per_actor:g}"
        size = f"{cpus:g} CPU(s) (backend.replicas_per_actor={replicas_per_actor} x {each})"
    if fits == 0:
        biggest = max((c for _, _, c in nodes), default=0.0)
        setting = (
            f"backend.replicas_per_actor <= {int(biggest // (cpus / replicas_per_actor))}"
            if replicas_per_actor > 1 and biggest >= cpus / replicas_per_actor
            else f"backend.cpus_per_actor <= {biggest:g}"
        )
        raise CapacityError(
            f"no actor of {size} fits a node of the Ray cluster ({listing}); valid: {setting}"
        )
    count = fits if workers is None else workers
    if count > fits:
        raise CapacityError(
            f"{count} actor(s) of {size} do not fit the Ray cluster's nodes ({listing}; "
            f"{fits} fit); valid: backend.actors <= {fits}"
        )
    idle = total - count * cpus
    if workers is None and idle > 0:
        used = ", ".join(f"{lab}: {n}" for lab, n in zip(labels, holds, strict=True))
        if placement == "all":
            per_replica = cpus / replicas_per_actor  # one replica's CPUs
            k = int(math.gcd(*(int(c) for _, _, c in nodes)) // per_replica)
            setting = f"backend.replicas_per_actor={k}, or " if k >= 1 else ""
            raise CapacityError(
                f"{count} actor(s) of {size} would leave {idle:g} of the cluster's {total:g} "
                f"CPUs idle ({listing}); valid: {setting}backend.placement=fit (take what fits)"
            )
        log.warning(
            "%d actor(s) of %s fit the nodes (%s; actors per node %s): %g CPU(s) stay idle "
            "(backend.placement=fit)",
            count,
            size,
            listing,
            used,
            idle,
        )
    return count


def node_cpus() -> list[tuple[str, str, float]]:
    """(node id, ip, CPUs) of every live node with CPUs, by ip and CPUs (lines read alike)."""
    found = [
        (n["NodeID"], n["NodeManagerAddress"], float(n["Resources"].get("CPU", 0)))
        for n in ray.nodes()
        if n["Alive"] and n["Resources"].get("CPU", 0) > 0
    ]
    return sorted(found, key=lambda n: (n[1], n[2], n[0]))


def live_nodes() -> list[tuple[str, str]]:
    """(node id, ip) of every live node with CPUs."""
    return [
        (n["NodeID"], n["NodeManagerAddress"])
        for n in ray.nodes()
        if n["Alive"] and n["Resources"].get("CPU", 0) > 0
    ]


def alive(node: str) -> bool:
    return any(n["NodeID"] == node and n["Alive"] for n in ray.nodes())


def _on_node(setup: Callable[[], Any] | None, driver: dict[str, str]) -> tuple[dict[str, str], Any]:
    """The node's versions, then its set-up's answer (not run on a node of other versions)."""
    found = cluster_versions()
    if differences(found, driver) or setup is None:
        return found, None
    return found, setup()


def set_up(
    node_setup: Callable[[], Any] | None,
    nodes: list[tuple[str, str]],
    done: dict,
    timeout_s: float = START_TIMEOUT_S,
) -> None:
    """Check each (node id, ip) not in `done` yet, pinned to it, on all of them at once (a
    table built on 80 nodes takes one build's time, not 80): its versions against the
    driver's, then node_setup, recording each answer in `done`; a node of other versions, one
    node_setup refuses, or whose answer differs from the others', is an error in one line
    naming it, and so is one that does not answer in `timeout_s`."""
    task = ray.remote(_on_node)
    pending = []
    driver = cluster_versions()
    for node, ip in nodes:
        if node in done:
            continue
        pinned = NodeAffinitySchedulingStrategy(node, soft=False)
        on_node = task.options(num_cpus=0, max_retries=0, scheduling_strategy=pinned)
        pending.append((node, ip, on_node.remote(node_setup, driver)))
    for node, ip, ref in pending:
        try:
            found, answer = ray.get(ref, timeout=timeout_s)
        except RayTaskError as e:
            refusal = " ".join(str(e.cause or e).split("\n")[0].split())  # node_setup's line
            raise NodeRefused(f"node {ip}: {refusal}", str(e)) from None
        except RayError as e:  # the task could not even run there (a package missing)
            raise NodeRefused(f"node {ip}: its check could not run: {_last_error(e)}") from None
        except GetTimeoutError:
            raise NodeRefused(
                f"node {ip} did not finish its set-up (versions, noise table) in {timeout_s:g} s"
            ) from None
        if diff := differences(found, driver):
            raise NodeRefused(
                f"node {ip} has other versions than the driver: {'; '.join(diff)} (every node "
                "runs Ray from the driver's environment: docs/cluster.md)"
            )
        if done and answer not in done.values():
            raise NodeRefused(f"node {ip} disagrees with the others on its set-up: {answer!r}")
        done[node] = answer


def death(e: RayActorError) -> str:
    """Ray's account of a death, in one line: why, with the exit type and detail it gives."""
    text = " ".join(str(e).split())
    why = re.search(r"The actor is dead because (.+?)\.", text)
    out = why.group(1) if why else text[:160]
    kind = re.search(r"Worker exit type: (\S+)", text)
    if kind:
        detail = re.search(r"Worker exit detail: (.+?\.)", text)
        out += f" ({kind.group(1)}" + (f": {detail.group(1)}" if detail else "") + ")"
    return out


def error_of(name: str, silent_for: float | None, e: Exception) -> WorkerError:
    """An actor's failure in one line: hung (killed past its deadline), dead, or raised."""
    if silent_for is not None:
        why = "past the deadline, backend.deadline_s"
        return WorkerDied(f"{name} was silent for {silent_for:.0f} s ({why}): killed as hung")
    if isinstance(e, RayActorError) and not e.actor_init_failed:
        how = "unavailable, taken for dead" if isinstance(e, ActorUnavailableError) else "died"
        return WorkerDied(f"{name} {how}: {death(e)}")
    if isinstance(e, RayActorError):  # not even its Shell was built (a package missing there)
        return NodeRefused(f"{name} could not be built on its node: {_last_error(e)}", str(e))
    cause = e.cause if isinstance(e, RayTaskError) else e
    summary = f"{type(cause).__name__}: {cause}".splitlines()[0]
    # a node pool's replica raised: its own traceback, not the actor's that passed it on
    inner = cause.details if isinstance(cause, WorkerError) and cause.details else ""
    return WorkerError(f"{name} failed: {summary}", inner or str(e))


def _last_error(e: Exception) -> str:
    """The innermost `SomeError: why` line of Ray's account (a traceback from the node)."""
    found = re.findall(r"^\s*(\w+(?:Error|Exception)\b.*)$", str(e), re.M)
    return " ".join((found[-1] if found else str(e).splitlines()[0]).split())[:300]


def unbuilt(ip: str, name: str, failed: str) -> NodeRefused:
    """An actor whose worker raised as it was built on node `ip` (its Shell says why)."""
    shared = " (the run directory must be on a file system every node shares: docs/cluster.md)"
    hint = shared if "FileNotFoundError" in failed else ""
    return NodeRefused(f"node {ip}: {name} could not build its worker: {failed}{hint}")


def say_placed(ips: list[str], replicas_per_actor: int) -> None:
    """The replicas on each node, in one line (each actor's own line named its node)."""
    per_node = dict.fromkeys(sorted(ips), 0)
    for ip in ips:
        per_node[ip] += replicas_per_actor
    where = ", ".join(f"{ip}: {n}" for ip, n in per_node.items())
    log.info("replicas per node: %s (%d actor(s))", where, len(ips))
