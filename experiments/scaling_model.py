"""A discrete-event model of one ES generation (Salimans et al. 2017, Algorithm 2) on a cluster:
the driver deals the episodes, gathers one scalar each, then broadcasts the returns and every
replica applies the update. A model, not a scheduler: real runs go through
es_atari/core/backends/ray.py. Costs come from experiments/scaling_calibrate.py. Processor
sharing: a serial process (driver, dealer, raylet) takes up to a core while it has work, the
actors share what is left, at most a core each; a message takes `latency_s`.

  before  one Ray call per task, one in flight per actor, a ray.wait over every call in flight
          per result; the tell by value to each actor, blocking gets in actor order; every
          replica computes the whole update, a machine's all at once (bandwidth: `contention`).
  after   chunks of max(1, remaining // (chunks x actors)) tasks, two in flight per actor; the
          tell put once (fetched once per machine), by reference; the gradient once per
          machine, 1/c by each replica, then each its own Adam step. With `dealers`, a pool per
          machine (backend.replicas_per_actor): its share dealt by the pool's pipes, one task at
          a time (the pipe costs; Ray's where none are given). Deterministic.
"""

from __future__ import annotations

import copy
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from experiments.scaling_engine import Machine, Serial, Sim, lpt_makespan, timings

__all__ = [
    "Costs",
    "Generation",
    "Layout",
    "Machine",
    "Rounds",
    "Serial",
    "Sim",
    "Update",
    "lpt_makespan",
    "timings",
]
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
    pipe_send_s: float = 0.0  # a node pool's dealer: one message to a replica (its pipe)
    pipe_recv_s: float = 0.0  # the same: one answer taken
    pipe_worker_s: float = 0.0  # a replica: one pipe message taken and answered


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
class Rounds:
    """What follows the map (es_atari/core/loop.py): `split`, the gradient's round (each
    machine's replicas compute their parts) apart from the tell's (each its Adam step); a
    checkpoint every `checkpoint_every` generations (0: none): one call to the first replica,
    `save_s` of its work, then a round to every other (ray.py `_call_first`, restart_from),
    its time spread over `checkpoint_every` generations. The default: one round, the tell."""

    split: bool = False
    checkpoint_every: int = 0
    save_s: float = 0.0


ONE_ROUND = Rounds()  # the tell alone: the model's generations before the loop's rounds


@dataclass(frozen=True)
class Layout:
    """`actors` actors spread over `machines` machines of `cores` cores each (round robin, as
    Ray's SPREAD); the driver on a machine of its own unless `driver_shares` (all on one).
    `one_box`: the machines are namespaces of one box whose `cores` they all share (the
    emulated network's, experiments/scaling_network.py); with `last_apart` > 0 the last of
    them has that many cores of its own instead (a node throttled by a cgroup's quota), and
    `background` of the box's cores are taken by what else runs on it (its idle cluster's
    daemons, measured)."""

    actors: int
    machines: int
    cores: float
    driver_shares: bool = False
    one_box: bool = False
    last_apart: float = 0.0
    background: float = 0.0  # one_box: cores the box's other processes take (measured idle)

    def machine_of(self, actor: int) -> int:
        return actor % self.machines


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
        rounds: Rounds = ONE_ROUND,
    ) -> None:
        if design not in DESIGNS:
            raise ValueError(f"design={design!r}; valid: {', '.join(DESIGNS)}")
        self.layout, self.costs, self.update, self.design = layout, costs, update, design
        self.dealers, self.chunks = dealers and design == "after", chunks
        self.rounds, self.stage = rounds, "both"  # stage: the update work of this round
        self.episodes = np.asarray(episodes, dtype=float)
        self.sim, self.marks = Sim(), {}
        counts = np.bincount([layout.machine_of(a) for a in range(layout.actors)])
        self.on_machine = [
            list(range(m, layout.actors, layout.machines)) for m in range(len(counts))
        ]
        idle = costs.idle_actor_cores
        if layout.one_box:
            busy = idle * layout.actors + layout.background
            self.machines = [Machine(self.sim, layout.cores, busy)] * len(counts)
            if layout.last_apart:
                self.machines[-1] = Machine(self.sim, layout.last_apart)
        else:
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
            getattr(self, "update_view", self).update_s = part + adam  # a pool view's too
            if self.stage != "both":  # a round of its own: each replica its part, or its step
                work = {"split": part, "tell": adam}.get(self.stage, 0.0)
                for a in group:

                    def own(a: int = a, m: int = m, work: float = work) -> None:
                        if m not in ready:
                            ready[m] = sim.now + (c.fetch_s if fetch else 0.0)
                        sim.at(max(sim.now, ready[m]), lambda: self._call(a, work, reply[a]))

                    server.submit(c.ref_submit_s, lambda f=own: sim.after(c.latency_s, f))
                continue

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
                    self._pool("before")._map(dealer, group, share, fin)  # a task at a time
                else:
                    sim.after(
                        c.fetch_s, lambda: self._pool("after")._tell(dealer, group, fin, False)
                    )

            self.driver.submit(cost, lambda f=start: sim.after(c.latency_s, f))

    def _pool(self, design: str) -> Generation:
        """This generation as a machine's pool sees it: its pipes' costs (if measured)."""
        if not self.costs.pipe_send_s:
            return self
        c, view = self.costs, copy.copy(self)
        view.costs = Costs(
            submit_s=c.pipe_send_s,
            get_s=c.pipe_recv_s,
            actor_call_s=c.pipe_worker_s,
            ref_submit_s=c.pipe_send_s,
            bcast_get_s=c.pipe_recv_s,
        )
        view.design, view.update_view = design, self  # its tell's update_s is this one's
        return view

    # -- the generation -----------------------------------------------------------------------

    def run(self) -> dict[str, float]:
        self.update_s = 0.0
        everyone = list(range(self.layout.actors))

        def one_round(done: Callable[[], None]) -> None:
            if self.dealers:
                self._by_dealers("tell", done)
            else:
                self._tell(self.driver, everyone, done, fetch=True)

        def told() -> None:
            self.marks["tell"] = self.sim.now

        def mapped() -> None:
            self.marks["map"] = self.sim.now
            self.marks["driver_map_cpu"] = self.driver.cpu_s
            self.after_map(one_round, told)

        if self.dealers:
            self._by_dealers("map", mapped)
        else:
            self._map(self.driver, everyone, list(range(len(self.episodes))), mapped)
        self.sim.run()
        return timings(self.marks, self.update_s, self.driver.cpu_s, self.rounds.checkpoint_every)

    def after_map(self, one_round: Callable[[Callable[[], None]], None], told: Callable) -> None:
        """The rounds of `self.rounds` after the map, then `told`: the split's, the tell's
        and, when due, the checkpoint's (its call to the first replica, then a round)."""
        r, c, sim = self.rounds, self.costs, self.sim
        stages = ["split", "tell"] if r.split else ["both"]
        first = 0.0 if getattr(self, "local_first", False) else c.latency_s  # replica 0's

        def checkpoint() -> None:
            self.marks["tell_end"] = sim.now
            if not r.checkpoint_every:
                return told()

            def saved() -> None:
                self.stage = "none"
                sim.after(first, lambda: self.driver.submit(c.get_s, lambda: one_round(told)))

            self.driver.submit(
                c.submit_s, lambda: sim.after(first, lambda: self._call(0, r.save_s, saved))
            )

        def next_stage() -> None:
            if not stages:
                return checkpoint()
            self.stage = stages.pop(0)
            if self.stage == "tell":
                self.marks["split"] = sim.now
            one_round(next_stage)

        next_stage()
