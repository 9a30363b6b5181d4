"""A discrete-event model of one ES generation (Salimans et al. 2017, Algorithm 2) on a cluster:
the driver deals the episodes to one actor per CPU, gathers one scalar each, then broadcasts the
returns and every replica applies the update. It is a model, not a scheduler: real runs go
through es_atari/core/backends/ray.py. Costs come from experiments/scaling_calibrate.py.

Processor sharing: a serial process (driver, dealer, raylet) takes up to a core while it has
work, the actors share what is left, at most a core each; a message takes `latency_s`.

  before  one Ray call per task, one in flight per actor, a ray.wait over every call in flight
          per result; the tell sent by value to each actor, blocking gets in actor order; every
          replica computes the whole update, a machine's all at once (bandwidth: `contention`).
  after   chunks of max(1, remaining // (chunks x actors)) tasks, two in flight per actor; the
          tell put once (fetched once per machine), sent by reference; the gradient computed
          once per machine, 1/c by each replica, then each its own Adam step. With `dealers`,
          one dealer per machine deals that machine's share (a static split). Deterministic.
"""

from __future__ import annotations

import heapq
import itertools
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

DESIGNS = ("before", "after")


_none: Callable[[], None] = lambda: None  # noqa: E731


@dataclass(frozen=True)
class Costs:
    """Seconds of CPU (of wall time: `latency_s`) per event; see scaling_calibrate.py."""

    submit_s: float = 0.0  # driver: one Ray call submitted (pickle, .remote)
    get_s: float = 0.0  # driver: one result taken (ray.get, unpickle), beside the wait
    wait_per_call_s: float = 0.0  # driver: ray.wait, per call in flight, once per result
    chunk_task_s: float = 0.0  # driver: each further task of a chunk (both ways)
    actor_call_s: float = 0.0  # actor: one Ray call, beside its work
    daemon_call_s: float = 0.0  # Ray's daemons on the actor's machine, per call
    bcast_submit_s: float = 0.0  # driver: the tell sent by value to one actor
    bcast_get_s: float = 0.0  # driver: one tell answer taken
    put_s: float = 0.0  # driver: the tell put once in the object store
    ref_submit_s: float = 0.0  # driver: the tell sent to one actor by reference
    fetch_s: float = 0.0  # a machine fetches the put object once
    latency_s: float = 0.0  # one message, one way
    idle_actor_cores: float = 0.0  # cores an idle actor's Ray threads take (shared cores)


@dataclass(frozen=True)
class Update:
    """The update on one machine: `full_s` for one process alone at this population and
    dimension (strategy.tell), `adam_s` its O(d) Adam step; k processes at once on a machine
    each take (1 + contention x (k - 1)) times as long (memory bandwidth shared)."""

    full_s: float = 0.0
    adam_s: float = 0.0
    contention: float = 0.0

    def slowdown(self, k: float) -> float:
        return 1.0 + self.contention * max(0.0, k - 1.0)


@dataclass(frozen=True)
class Layout:
    """`actors` actors spread over `machines` machines of `cores` cores each (round robin, as
    Ray's SPREAD); the driver on a machine of its own unless `driver_shares` (all on one)."""

    actors: int
    machines: int
    cores: float
    driver_shares: bool = False

    def machine_of(self, actor: int) -> int:
        return actor % self.machines


# --- the engine -----------------------------------------------------------------------------


class Sim:
    def __init__(self) -> None:
        self.now = 0.0
        self._heap: list[tuple[float, int, Callable[[], None]]] = []
        self._seq = itertools.count()

    def at(self, t: float, fn: Callable[[], None]) -> None:
        heapq.heappush(self._heap, (t, next(self._seq), fn))

    def after(self, dt: float, fn: Callable[[], None]) -> None:
        self.at(self.now + dt, fn)

    def run(self) -> None:
        while self._heap:
            self.now, _, fn = heapq.heappop(self._heap)
            fn()


class Machine:
    """Processor sharing: priority jobs take up to a core each, the rest share what is left."""

    def __init__(self, sim: Sim, cores: float, background: float = 0.0) -> None:
        self.sim, self.cores, self.background = sim, cores, background
        self.jobs: dict[int, list] = {}  # id -> [remaining, priority, callback, rate]
        self._ids, self._last, self._version = itertools.count(), 0.0, 0

    def start(self, work: float, priority: bool, done: Callable[[], None]) -> None:
        self._advance()
        self.jobs[next(self._ids)] = [max(0.0, work), priority, done, 0.0]
        self._reschedule()

    def _advance(self) -> None:
        dt = self.sim.now - self._last
        if dt > 0:
            for job in self.jobs.values():
                job[0] -= job[3] * dt
        self._last = self.sim.now

    def _reschedule(self) -> None:
        left = max(1e-9, self.cores - self.background)
        prio = [j for j in self.jobs.values() if j[1]]
        rest = [j for j in self.jobs.values() if not j[1]]
        for j in prio:
            j[3] = min(1.0, left / len(prio))
        left = max(1e-9 * len(rest), left - sum(j[3] for j in prio))
        for j in rest:
            j[3] = min(1.0, left / len(rest))
        self._version += 1
        if self.jobs:
            soonest = min(max(0.0, j[0]) / j[3] for j in self.jobs.values())
            version = self._version
            self.sim.after(soonest, lambda: self._tick(version))

    def _tick(self, version: int) -> None:
        if version != self._version:
            return
        self._advance()
        done = [k for k, j in self.jobs.items() if j[0] <= 1e-12]
        callbacks = [self.jobs.pop(k)[2] for k in done]
        self._reschedule()
        for fn in callbacks:
            fn()


class Serial:
    """One thread that runs its jobs one at a time, in order: the driver, a dealer, a raylet
    (priority jobs) or an actor. `work` may be a callable, evaluated when the job starts."""

    def __init__(self, machine: Machine, priority: bool = True) -> None:
        self.machine, self.priority = machine, priority
        self.queue: deque = deque()
        self.busy, self.cpu_s = False, 0.0

    def submit(self, work: float | Callable[[], float], done: Callable[[], None]) -> None:
        self.queue.append((work, done))
        if not self.busy:
            self._next()

    def _next(self) -> None:
        self.busy = bool(self.queue)
        if self.busy:
            work, done = self.queue.popleft()
            seconds = work() if callable(work) else work
            self.cpu_s += seconds
            self.machine.start(seconds, self.priority, lambda: (done(), self._next()))


# --- one generation --------------------------------------------------------------------------


class Generation:
    """One generation's map and tell under `design` on `layout`; `run()` gives its times."""

    def __init__(
        self,
        layout: Layout,
        costs: Costs,
        update: Update,
        episodes: Sequence[float],
        design: str,
        dealers: bool = False,
        chunks: int = 2,
    ) -> None:
        if design not in DESIGNS:
            raise ValueError(f"design={design!r}; valid: {', '.join(DESIGNS)}")
        self.layout, self.costs, self.update, self.design = layout, costs, update, design
        self.dealers, self.chunks = dealers and design == "after", chunks
        self.episodes = np.asarray(episodes, dtype=float)
        self.sim, self.marks = Sim(), {}
        counts = np.bincount([layout.machine_of(a) for a in range(layout.actors)])
        self.on_machine = [
            list(range(m, layout.actors, layout.machines)) for m in range(len(counts))
        ]
        idle = costs.idle_actor_cores
        self.machines = [Machine(self.sim, layout.cores, idle * n) for n in counts]
        self.raylets = [Serial(m) for m in self.machines]
        self.actors = [
            Serial(self.machines[layout.machine_of(a)], priority=False)
            for a in range(layout.actors)
        ]
        self.driver = Serial(self.machines[0] if layout.driver_shares else Machine(self.sim, 1.0))

    def _call(self, a: int, work: float, done: Callable[[], None], ray_call: bool = True) -> None:
        """Actor `a` runs `work` (a Ray call's own costs added, on both sides of the machine)."""
        if ray_call:
            if self.costs.daemon_call_s:
                self.raylets[self.layout.machine_of(a)].submit(self.costs.daemon_call_s, _none)
            work += self.costs.actor_call_s
        self.actors[a].submit(work, done)

    # -- map --------------------------------------------------------------------------------

    def _map(self, server: Serial, actors: list[int], tasks: list[int], done: Callable) -> None:
        c, sim, ep, after = self.costs, self.sim, self.episodes, self.design == "after"
        pending, state = deque(tasks), {"inflight": 0, "left": len(tasks)}
        width = self.chunks * len(actors)

        def deal(a: int) -> None:
            if not pending:
                return
            k = max(1, len(pending) // width) if after else 1
            ids = [pending.popleft() for _ in range(min(k, len(pending)))]
            work = float(ep[ids].sum())
            state["inflight"] += 1

            def arrive() -> None:
                self._call(a, work, lambda: sim.after(c.latency_s, lambda: back(a, len(ids))))

            server.submit(
                c.submit_s + c.chunk_task_s * (len(ids) - 1),
                lambda: sim.after(c.latency_s, arrive),
            )

        def back(a: int, k: int) -> None:
            server.submit(
                lambda: c.get_s + c.wait_per_call_s * state["inflight"], lambda: got(a, k)
            )

        def got(a: int, k: int) -> None:
            state["inflight"] -= 1
            state["left"] -= k
            deal(a)
            if state["left"] == 0:
                done()

        for _ in range(2 if after else 1):
            for a in actors:
                deal(a)
        if not tasks:
            done()

    # -- tell -------------------------------------------------------------------------------

    def _answers(self, server: Serial, actors: list[int], done: Callable) -> Callable[[int], None]:
        """Blocking gets in actor order, as broadcast reads them."""
        arrived, state = set(), {"next": 0, "getting": False}

        def pump() -> None:
            while not state["getting"] and state["next"] < len(actors):
                if actors[state["next"]] not in arrived:
                    return
                state["getting"] = True

                def taken() -> None:
                    state["next"] += 1
                    state["getting"] = False
                    if state["next"] == len(actors):
                        done()
                    else:
                        pump()

                server.submit(self.costs.bcast_get_s, taken)

        def answer(a: int) -> None:
            arrived.add(a)
            pump()

        return answer

    def _tell(self, server: Serial, actors: list[int], done: Callable, fetch: bool) -> None:
        c, u, sim, cores = self.costs, self.update, self.sim, self.layout.cores
        answer = self._answers(server, actors, done)
        reply = {a: (lambda a=a: sim.after(c.latency_s, lambda: answer(a))) for a in actors}
        by_machine: dict[int, list[int]] = {}
        for a in actors:
            by_machine.setdefault(self.layout.machine_of(a), []).append(a)
        if self.design == "before":
            for a in actors:
                k = min(len(by_machine[self.layout.machine_of(a)]), cores)
                work = u.full_s * u.slowdown(k)
                self.update_s = work
                server.submit(
                    c.bcast_submit_s,
                    lambda a=a, w=work: sim.after(c.latency_s, lambda: self._call(a, w, reply[a])),
                )
            return
        server.submit(c.put_s, _none)
        ready: dict[int, float] = {}  # machine -> when its copy of the object is there
        parts_done: dict[int, int] = {}
        for m, group in by_machine.items():
            k = min(len(group), cores)
            part = u.full_s / len(group) * u.slowdown(k)
            adam = u.adam_s * u.slowdown(k)
            self.update_s = part + adam

            def part_done(m: int = m, group: list[int] = group, adam: float = adam) -> None:
                parts_done[m] = parts_done.get(m, 0) + 1
                if parts_done[m] == len(group):  # the gradient is whole: every replica's step
                    for a in group:
                        self._call(a, adam, reply[a], ray_call=False)

            for a in group:

                def arrive(a: int = a, m: int = m, part: float = part, pd=part_done) -> None:
                    if m not in ready:
                        ready[m] = sim.now + (c.fetch_s if fetch else 0.0)
                    sim.at(max(sim.now, ready[m]), lambda: self._call(a, part, pd))

                server.submit(c.ref_submit_s, lambda f=arrive: sim.after(c.latency_s, f))

    # -- dealers: one per machine, each dealing its machine's share ---------------------------

    def _by_dealers(self, phase: str, done: Callable) -> None:
        c, sim, n = self.costs, self.sim, len(self.on_machine)
        tasks = list(range(len(self.episodes)))
        left = {"n": n}

        def node_done() -> None:
            left["n"] -= 1
            if left["n"] == 0:
                done()

        if phase == "tell":
            self.driver.submit(c.put_s, _none)
        for m, group in enumerate(self.on_machine):
            dealer = Serial(self.machines[m])
            share = tasks[m::n]
            extra = c.chunk_task_s * max(0, len(share) - 1) if phase == "map" else 0.0
            cost = (c.submit_s if phase == "map" else c.ref_submit_s) + extra
            back_cost = (c.get_s if phase == "map" else c.bcast_get_s) + extra

            def back(cost: float = back_cost) -> None:
                self.driver.submit(
                    lambda: cost + c.wait_per_call_s * left["n"], lambda: node_done()
                )

            def start(dealer: Serial = dealer, share=share, group=group, back=back) -> None:
                fin = lambda: sim.after(c.latency_s, back)  # noqa: E731
                if phase == "map":
                    self._map(dealer, group, share, fin)
                else:
                    sim.after(c.fetch_s, lambda: self._tell(dealer, group, fin, fetch=False))

            self.driver.submit(cost, lambda f=start: sim.after(c.latency_s, f))

    # -- the generation -----------------------------------------------------------------------

    def run(self) -> dict[str, float]:
        self.update_s = 0.0
        everyone = list(range(self.layout.actors))

        def told() -> None:
            self.marks["tell"] = self.sim.now

        def mapped() -> None:
            self.marks["map"] = self.sim.now
            self.marks["driver_map_cpu"] = self.driver.cpu_s
            if self.dealers:
                self._by_dealers("tell", told)
            else:
                self._tell(self.driver, everyone, told, fetch=True)

        if self.dealers:
            self._by_dealers("map", mapped)
        else:
            self._map(self.driver, everyone, list(range(len(self.episodes))), mapped)
        self.sim.run()
        return timings(self.marks, self.update_s, self.driver.cpu_s)


def lpt_makespan(episodes: Sequence[float], cpus: int) -> float:
    """The ideal schedule's length: episodes longest first, each to the least loaded CPU."""
    loads = [0.0] * max(1, min(cpus, len(episodes)))  # all 0: a heap already
    for e in sorted(episodes, reverse=True):
        heapq.heapreplace(loads, loads[0] + e)
    return max(loads)


def timings(marks: dict[str, float], update_s: float, driver_cpu_s: float) -> dict[str, float]:
    return {  # a simulated generation's row: its end, the map's and the tell's, the driver's CPU
        "seconds_per_generation": marks["tell"],
        "map_s": marks["map"],
        "tell_s": marks["tell"] - marks["map"],
        "update_s": update_s,
        "driver_cpu_s": driver_cpu_s,
        "driver_map_busy": marks["driver_map_cpu"] / max(1e-12, marks["map"]),
    }
