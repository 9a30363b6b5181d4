"""The reference's batch rule in the cluster model (experiments/scaling_model.py): the first
episodes to finish complete the batch (openai/evolution-strategies-starter, es_distributed/es.py
run_master: results are popped as they arrive until the minimums are met, whichever workers
sent them; results for an older theta are dropped). As built (es.batch_rule=first_to_finish on
backend=ray with node pools: es_atari/core/batches.py, backends/ray_first.py):

  map    the driver deals a stream of members twice the batch (`STREAM`, es.draw) in member
         order, keeping each node topped up with two tasks a replica; each node keeps one call
         of the driver's in flight and answers it as soon as a task ends, with every result
         since its last answer; the driver counts them, and sends the node as many tasks again
         with its next call. Once `batch` have come back it sends every node one call
         (close_generation, beside the call it holds), which drops the tasks the node holds and
         cuts its replicas' episodes where they are (their steps lost: `aborted_cpu_s`); the
         map ends when every node has answered the call it held.
  after  the loop's rounds (split, tell, checkpoints), as `on_demand`'s.

No CPU waits for another's tail; what it costs is the episodes cut short, a call per answer
and the close's calls.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from experiments.scaling_dealers import DealerGeneration, Node
from experiments.scaling_engine import timings

STREAM = 2.0  # the members the ask draws, as a multiple of the batch (conf es.draw)


def stream_of(episodes: np.ndarray, seed: int = 0) -> np.ndarray:
    """A generation's members in dealing order: its episodes, then as many again drawn from
    them (the members past the batch that the ask draws and only the fastest reach)."""
    rng = np.random.default_rng(seed)
    extra = rng.choice(episodes, size=int(len(episodes) * (STREAM - 1.0)))
    return np.concatenate([episodes, extra])


class FirstToFinishGeneration(DealerGeneration):
    """One generation whose batch is its first `batch` tasks back at the driver."""

    def __init__(self, *workload: Any, batch: int, **dealing: Any) -> None:
        layout, costs, update, episodes = workload
        super().__init__(layout, costs, update, stream_of(np.asarray(episodes)), **dealing)
        self.batch = batch
        self.aborted_cpu_s = 0.0
        self.reported, self.dealt, self.calls = 0, 0, 0
        self.closed = False

    def _deal(self, node: Node, k: int) -> None:
        """The driver's call to `node` with the next k members (none left: a call that only
        waits for its results)."""
        c, sim, i = self.costs, self.sim, node.index
        ids = list(range(self.dealt, min(self.dealt + k, len(self.episodes))))
        self.dealt += len(ids)
        self.calls += 1
        arrive = lambda: node.take_call(lambda: self._held(node, ids))  # noqa: E731
        cost = c.submit_s + c.chunk_task_s * max(0, len(ids) - 1)
        self.driver.submit(cost, lambda: sim.after(self.root.latency(i), arrive))

    def _held(self, node: Node, ids: list[int]) -> None:
        node.state["call"] = True
        node.give(ids, _none)
        self._answer(node)

    def _answer(self, node: Node) -> None:
        """The call it holds answered, once a task has ended (or it holds none, or it is
        closed): every result since the last."""
        st, c, sim = node.state, self.costs, self.sim
        if not st["call"] or not (st["ended"] or node.closed or not node.range_of):
            return
        k, st["ended"], st["call"] = st["ended"], 0, False
        cost = c.get_s + c.chunk_task_s * max(0, k - 1)
        back = lambda: self.driver.submit(cost, lambda: self._answered(node, k))  # noqa: E731
        sim.after(self.root.latency(node.index), back)

    def _answered(self, node: Node, k: int) -> None:
        self.reported += k
        if self.closed:
            self.left -= 1
            if self.left == 0:
                self.mapped()
            return
        if self.reported >= self.batch:
            return self._close()
        self._deal(node, k)  # topped up again: as many tasks as came back

    def _close(self) -> None:
        """A call to each node (beside the one it holds): it stops; the map ends when every
        node has answered the call it held."""
        c, sim = self.costs, self.sim
        self.closed = True
        nodes = self.root.children
        # every node but the one whose answer closed the batch has one call outstanding: held,
        # on its way there, or its answer on the way back
        self.left = len(nodes) - 1
        if self.left <= 0:
            return self.mapped()
        for node in nodes:
            stop = lambda n=node: n.take_call(lambda: self._stop(n))  # noqa: E731
            self.driver.submit(
                c.submit_s, lambda f=stop, n=node: sim.after(self.root.latency(n.index), f)
            )

    def _stop(self, node: Node) -> None:
        node.closed = True
        node.pool.clear()
        node.range_of.clear()
        for a in node.children:
            self.aborted_cpu_s += self.actors[a].abort()
        self._answer(node)

    def run(self) -> dict[str, float]:
        self.update_s = 0.0
        root, c, sim = self.root, self.costs, self.sim

        def told() -> None:
            self.marks["tell"] = sim.now

        def one_round(done: Callable[[], None]) -> None:
            self.driver.submit(c.put_s, lambda: None)
            root.tell(done)

        def mapped() -> None:
            self.marks["map"] = sim.now
            self.marks["driver_map_cpu"] = self.driver.cpu_s
            self.after_map(one_round, told)

        self.mapped = mapped
        for node in root.children:
            node.state = {"call": False, "ended": 0}

            def ended(tasks: int, node: Node = node) -> None:
                node.state["ended"] += tasks
                self._answer(node)

            node.on_got = ended
            self._deal(node, HELD * len(node.children))
        sim.run()
        return {
            **timings(self.marks, self.update_s, self.driver.cpu_s, self.rounds.checkpoint_every),
            "aborted_cpu_s": self.aborted_cpu_s,
            "driver_calls": self.calls,
        }


HELD = 2  # tasks a replica may hold (es_atari/core/backends/ray_first.py HELD)


def _none() -> None:
    return None


def first_bound(episodes: np.ndarray, cpus: int, batch: int) -> float:
    """The rule with free messages: each CPU takes the next member of the stream as it frees;
    the generation ends at the `batch`-th episode to finish."""
    import heapq

    stream, ends = stream_of(np.asarray(episodes)), []
    free = [0.0] * cpus  # all 0: a heap already
    for e in stream[: batch + cpus]:  # past these, none can end before the batch-th
        t = heapq.heappop(free) + e
        ends.append(t)
        heapq.heappush(free, t)
    return float(np.partition(ends, batch - 1)[batch - 1])
