"""The engine of the cluster model (experiments/scaling_model.py): an event queue, machines
whose cores are shared by processor sharing, and serial processes that run one job at a time."""

from __future__ import annotations

import heapq
import itertools
from collections import deque
from collections.abc import Callable, Sequence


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

    def start(self, work: float, priority: bool, done: Callable[[], None]) -> int:
        self._advance()
        job = next(self._ids)
        self.jobs[job] = [max(0.0, work), priority, done, 0.0]
        self._reschedule()
        return job

    def cancel(self, job: int) -> float:
        """The job ends now, unfinished: its callback never runs, its core goes to the rest.
        Returns the work it had left."""
        self._advance()
        left = self.jobs.pop(job, [0.0])[0]
        self._reschedule()
        return max(0.0, left)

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
        self.job: int | None = None  # the machine's id of the job it runs
        self.job_s = 0.0  # that job's work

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
            self.job_s = seconds
            self.job = self.machine.start(seconds, self.priority, lambda: (done(), self._next()))

    def abort(self) -> float:
        """Its queue dropped and its job cancelled (a replica told its batch is full); returns
        the work that job had done, now lost."""
        self.queue.clear()
        lost = 0.0
        if self.busy and self.job is not None:
            left = self.machine.cancel(self.job)
            lost = self.job_s - left
            self.cpu_s -= left
        self.busy, self.job = False, None
        return lost


def lpt_makespan(episodes: Sequence[float], cpus: int) -> float:
    """The ideal schedule's length: episodes longest first, each to the least loaded CPU."""
    loads = [0.0] * max(1, min(cpus, len(episodes)))  # all 0: a heap already
    for e in sorted(episodes, reverse=True):
        heapq.heapreplace(loads, loads[0] + e)
    return max(loads)


def timings(
    marks: dict[str, float], update_s: float, driver_cpu_s: float, every: int = 0
) -> dict[str, float]:
    """A simulated generation's row: its end, the map's and the tell's, the driver's CPU. A
    checkpoint (after `tell_end`) is spread over the `every` generations it comes once in."""
    end = marks["tell"]
    if every and "tell_end" in marks:
        end = marks["tell_end"] + (marks["tell"] - marks["tell_end"]) / every
    return {
        "seconds_per_generation": end,
        "map_s": marks["map"],
        "tell_s": end - marks["map"],
        "checkpoint_s": marks["tell"] - marks.get("tell_end", marks["tell"]),
        "update_s": update_s,
        "driver_cpu_s": driver_cpu_s,
        "driver_map_busy": marks["driver_map_cpu"] / max(1e-12, marks["map"]),
    }
