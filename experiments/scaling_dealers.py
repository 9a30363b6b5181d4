"""The `after_dealers` design of the cluster model (experiments/scaling_model.py): dealers that
take ranges of tasks on demand, the design the Ray backend would build next.

  map    the driver hands each dealer below it ranges of max(1, remaining // (DIVISOR x its
         dealers)) tasks (guided), two ranges in flight per dealer, and takes one message back
         per range, when every task of it is done. A machine's dealer deals what it holds to its
         own actors as the `after` design does (chunks of max(1, held // (CHUNKS x actors)),
         two in flight per actor). With `group` > 0 a second level: one dealer per `group`
         machines (on the first of them) between the driver and the machines' dealers.
  tell   the tell put once by the driver, sent by reference down the tree (one call per child
         at each level, one answer back); a machine's dealer fetches it once and sends it to
         its actors as `after` does: each computes 1/c of the machine's gradient, then its own
         Adam step.

A dealer is a serial process on a machine: its calls (the same measured per-call costs as the
driver's) take up to a core of that machine, shared with its actors.
"""

from __future__ import annotations

import itertools
from collections import deque
from collections.abc import Callable
from typing import Any

from experiments.scaling_model import ONE_ROUND, Generation, Rounds, Serial, timings

DIVISOR = 2  # a range is at most remaining // (DIVISOR x dealers below)
IN_FLIGHT = 2  # ranges (chunks, for actors) in flight per child
FEED = 1.0  # a dealer left with under FEED x its actors' tasks undealt asks for a range more


class Node:
    """A process that deals: the driver, a group's dealer or a machine's dealer. Its children
    are actors (`leaf`) or dealers; it holds the tasks it was given and not yet dealt."""

    def __init__(
        self, gen: DealerGeneration, server: Serial, children: list, leaf: bool, divisor: int
    ) -> None:
        self.gen, self.server, self.children = gen, server, children
        self.leaf, self.divisor = leaf, divisor
        # the least a child is dealt: a task per actor below it (1 for an actor)
        self.floor = [1 if leaf else max(1, int(gen.floor * c.actors_below)) for c in children]
        self.actors_below = len(children) if leaf else sum(c.actors_below for c in children)
        self.pipes = leaf and gen.pipes  # a node pool: a task at a time to each replica, by pipe
        in_flight = 1 if self.pipes else IN_FLIGHT
        self.pool: deque[int] = deque()
        self.range_of: dict[int, int] = {}  # task -> the range it came in
        self.left: dict[int, int] = {}  # range -> its tasks not done
        self.done: dict[int, Callable[[], None]] = {}
        self.in_flight = in_flight
        self.hungry: deque[int] = deque(i for _ in range(in_flight) for i in range(len(children)))
        self.calls, self._ranges, self.ranges_dealt = 0, itertools.count(), 0
        self.ranges = [0] * len(children)  # calls in flight to each child
        self.parent: Node | None = None
        self.index, self.asking = 0, False
        self.closed = False  # its batch is full (experiments/scaling_first.py): deals no more
        self.on_got: Callable[[int], None] | None = None  # told of each range's tasks back
        if not leaf:
            for i, child in enumerate(children):
                child.parent, child.index = self, i

    def take_call(self, then: Callable[[], None]) -> None:
        """A Ray call arrives at this dealer (an actor): what taking it costs, as an actor's."""
        c = self.gen.costs
        self.server.submit(c.actor_call_s + c.daemon_call_s, then)

    def give(self, ids: list[int], done: Callable[[], None]) -> None:
        """A range arrives: `done` when every task of it is done."""
        if self.closed:
            return
        rid = next(self._ranges)
        self.left[rid], self.done[rid] = len(ids), done
        for t in ids:
            self.range_of[t] = rid
        self.pool.extend(ids)
        if not ids:
            self.done.pop(rid)()
        self.pump()

    def pump(self) -> None:
        while self.pool and self.hungry and not self.closed:
            self.deal(self.hungry.popleft())
        parent, feed = self.parent, self.gen.feed
        if parent and feed and not self.asking and len(self.pool) < feed * self.actors_below:
            self.asking = True  # running low: one message up asks for a range more
            c, sim = self.gen.costs, self.gen.sim
            sim.after(
                parent.latency(self.index),
                lambda: parent.server.submit(c.get_s, parent.asked(self)),
            )

    def asked(self, child: Node) -> Callable[[], None]:
        def deal() -> None:
            child.asking = False
            if self.pool:
                self.deal(child.index)

        return deal

    def latency(self, i: int) -> float:
        """One message to child i or back: none between the driver and its own machine's
        dealer when the generation says so (`local_first`), a network's otherwise."""
        local = self.gen.local_first and self is self.gen.root and i == 0 and self.children[0].leaf
        return 0.0 if local else self.gen.costs.latency_s

    def deal(self, i: int) -> None:
        c, sim = self.gen.costs, self.gen.sim
        k = max(self.floor[i], len(self.pool) // (self.divisor * len(self.children)))
        ids = [self.pool.popleft() for _ in range(1 if self.pipes else min(k, len(self.pool)))]
        self.calls += 1
        self.ranges_dealt += 1
        child = self.children[i]
        self.ranges[i] += 1
        back = lambda: sim.after(self.latency(i), lambda: self.back(i, ids))  # noqa: E731
        if self.pipes:  # the pool's pipes: their measured costs, no Ray call, no latency
            work = float(self.gen.episodes[ids].sum()) + c.pipe_worker_s
            back = lambda: self.back(i, ids)  # noqa: E731
            arrive = lambda: self.gen._call(child, work, back, ray_call=False)  # noqa: E731
            self.server.submit(c.pipe_send_s, arrive)
            return
        if self.leaf:
            work = float(self.gen.episodes[ids].sum())
            arrive = lambda: self.gen._call(child, work, back)  # noqa: E731
        else:  # the dealer takes the Ray call (its own and its daemons' cost), then deals
            arrive = lambda: child.take_call(lambda: child.give(ids, back))  # noqa: E731
        self.server.submit(
            c.submit_s + c.chunk_task_s * (len(ids) - 1), lambda: sim.after(self.latency(i), arrive)
        )

    def back(self, i: int, ids: list[int]) -> None:
        c = self.gen.costs
        if self.pipes:
            self.server.submit(c.pipe_recv_s, lambda: self.got(i, ids))
            return
        self.server.submit(
            lambda: c.get_s + c.wait_per_call_s * self.calls, lambda: self.got(i, ids)
        )

    def got(self, i: int, ids: list[int]) -> None:
        if self.closed:
            return
        self.calls -= 1
        self.ranges[i] -= 1
        for t in ids:
            rid = self.range_of.pop(t)
            self.left[rid] -= 1
            if self.left[rid] == 0:
                del self.left[rid]
                self.done.pop(rid)()
        if self.ranges[i] < self.in_flight:
            self.hungry.append(i)
        self.pump()
        if self.on_got is not None:
            self.on_got(len(ids))

    def tell(self, done: Callable[[], None]) -> None:
        """The tell below this node; `done` once every child has answered."""
        gen, c, sim = self.gen, self.gen.costs, self.gen.sim
        if self.leaf:  # a machine's dealer: fetch the object once, then as `after` does
            view = gen._pool("after") if self.pipes else gen  # a node pool: by its pipes
            local = self.parent is not None and self.parent.latency(self.index) == 0.0
            sim.after(
                0.0 if local else c.fetch_s,
                lambda: self.take_call(
                    lambda: view._tell(self.server, self.children, done, fetch=False)
                ),
            )
            return
        state = {"left": len(self.children)}

        def answered() -> None:
            state["left"] -= 1
            if state["left"] == 0:
                done()

        def answer(i: int) -> Callable[[], None]:
            return lambda: sim.after(
                self.latency(i), lambda: self.server.submit(c.bcast_get_s, answered)
            )

        for i, child in enumerate(self.children):
            self.server.submit(
                c.ref_submit_s,
                lambda ch=child, i=i: sim.after(self.latency(i), lambda: ch.tell(answer(i))),
            )


class DealerGeneration(Generation):
    """One generation of `after_dealers` on `layout`: a dealer per machine, and with `group` a
    dealer per `group` machines above them; `run()` gives its times as Generation's does."""

    def __init__(
        self,
        *workload: Any,
        chunks: int = 2,
        group: int = 0,
        floor: float = 0.0,
        feed: float = FEED,
        divisor: int = DIVISOR,
        pipes: bool = False,
        rounds: Rounds = ONE_ROUND,
        local_first: bool = False,
    ) -> None:
        """`workload`: Generation's layout, costs, update and episodes. `divisor`: the
        driver's ranges are remaining // (divisor x dealers); `pipes`: each machine's dealer is
        a node pool, dealing a task at a time to each replica by its pipes (their measured
        costs), as the backend's pool per node does; `rounds`: what follows the map
        (scaling_model.Rounds); `local_first`: the driver on the first machine, its messages
        to that machine's dealer through no network (the validation's head node)."""
        super().__init__(*workload, "after", chunks=chunks, rounds=rounds)
        self.pipes, self.local_first = pipes, local_first  # local_first: the driver's machine
        self.feed = feed  # a dealer with under feed x its actors' tasks undealt asks for more
        self.floor = floor  # a dealer's range is at least floor x the actors below it
        machines = [
            Node(self, Serial(self.machines[m]), group_, True, chunks)
            for m, group_ in enumerate(self.on_machine)
        ]
        below: list[Node] = machines
        if group and group < len(machines):
            below = [
                Node(self, Serial(self.machines[g]), machines[g : g + group], False, DIVISOR)
                for g in range(0, len(machines), group)
            ]
        self.group = group
        self.root = Node(self, self.driver, below, False, divisor)
        self.nodes = [self.root, *(below if below is not machines else []), *machines]

    def run(self) -> dict[str, float]:
        self.update_s = 0.0

        def told() -> None:
            self.marks["tell"] = self.sim.now

        def one_round(done: Callable[[], None]) -> None:  # each put once, sent down the tree
            self.driver.submit(self.costs.put_s, lambda: None)
            self.root.tell(done)

        def mapped() -> None:
            self.marks["map"] = self.sim.now
            self.marks["driver_map_cpu"] = self.driver.cpu_s
            self.after_map(one_round, told)

        self.root.give(list(range(len(self.episodes))), mapped)
        self.sim.run()
        return {
            **timings(self.marks, self.update_s, self.driver.cpu_s, self.rounds.checkpoint_every),
            "driver_ranges": self.root.ranges_dealt,
            "dealer_cpu_s_max": max(n.server.cpu_s for n in self.nodes[1:]),
        }
