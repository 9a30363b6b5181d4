"""Strong scaling, as the paper's Figure 1 judges it: the speedup of one generation from one
18-CPU machine to a cluster (Salimans et al. 2017, §3.1 and Figure 1: 657 minutes on 18 CPUs,
10 on 1,440, a speedup of 65.7), for the designs a cluster user can run:

  equal_shares  a pool per node, each dealt one equal share of the generation (the backend's
                `backend.replicas_per_actor=18` until 2026-12-25; the model's `after` with
                dealers)
  on_demand     a pool per node fed ranges on demand (the backend's since 2026-12-25:
                es_atari/core/backends/ray.py `_deal`): ranges of remaining // (CHUNKS x
                machines) tasks and at least a task per replica, two calls in flight per
                machine, each pool dealing a task at a time to its replicas by its pipes (the
                model's `after_dealers` with those settings)
  first_to_finish
                es.batch_rule=first_to_finish: the reference's rule, the first members back
                make the batch, each node's results told as they end, the rest cut
                (experiments/scaling_first.py; the backend's es_atari/core/backends/ray_first.py)

with every measured cost counted once, and beside them two bounds on the same episodes with
free messages, no update and no broadcast: `bound_greedy`, online list scheduling (each CPU
takes the next episode in member order as it frees, what a dealer that knows no lengths can
do), and `bound_lpt`, longest first onto the least loaded CPU (clairvoyant); and for the
first-to-finish rule its own reference, `free_first`: the rule with free messages, each CPU
playing the next member as it frees, the generation ending at the batch-th episode to end
(scaling_first.first_bound; not a strict bound, as which members finish first depends on
where they were dealt). Each speedup is
the mean generation time on 18 CPUs over the mean on n, over the workload's sampled
generations. A row `slow_node` has one machine of the cluster 5% slower than the rest."""

from __future__ import annotations

import functools
import heapq
from collections.abc import Sequence
from typing import Any

import numpy as np

from experiments import scaling_cluster as sc
from experiments.scaling_dealers import DealerGeneration
from experiments.scaling_first import FirstToFinishGeneration, first_bound
from experiments.scaling_model import Generation, Rounds, lpt_makespan

BASE_CPUS = 18  # one machine of the paper's (Figure 1)
SPEEDUP_CPUS = (720, 1440, 10_000)  # the paper's Atari and Humanoid clusters, and 10,000
SLOW_NODE = 0.95  # one machine's speed, for the slow_node rows
AIM_SPEEDUP_1440 = 72.0  # 0.9 of linear from 18 to 1,440 CPUs (the paper shows 65.7)
DESIGNS = ("equal_shares", "on_demand", "first_to_finish")


def greedy_makespan(episodes: Sequence[float], cpus: int) -> float:
    """Online list scheduling: episodes in member order, each to the CPU that frees first."""
    loads = [0.0] * max(1, min(cpus, len(episodes)))
    for e in episodes:
        heapq.heapreplace(loads, loads[0] + e)
    return max(loads)


def _mean_time(schedule: Any, gens: Sequence[Any], cpus: int) -> float:
    return float(np.mean([schedule(np.asarray(e), cpus) for e in gens]))


def generation_s(
    design: str,
    cpus: int,
    work: Any,
    costs: Any,
    upd: Any,
    slow: bool,
    rounds: Rounds,
    batch: int = 0,
) -> float:
    """One generation's seconds under `design` (`batch`: first_to_finish's, in tasks)."""
    layout, divisor = sc.layout_for(cpus), sc.chunk_divisor()
    dealing: dict[str, Any] = {
        "chunks": divisor,
        "floor": 1.0,
        "divisor": divisor,
        "pipes": True,
        "feed": 0.0,  # a pool asks for nothing: its next range comes with its calls' answers
        "rounds": rounds,
    }
    if design == "equal_shares":
        model: Any = Generation(layout, costs, upd, work, "after", True, divisor, rounds)
    elif design == "first_to_finish":
        model = FirstToFinishGeneration(layout, costs, upd, work, batch=batch, **dealing)
    else:
        model = DealerGeneration(layout, costs, upd, work, **dealing)
    if slow and len(model.machines) > 1:
        model.machines[-1].cores *= SLOW_NODE  # its actors run at 0.95 of a core each
    return float(model.run()["seconds_per_generation"])


def speedup_rows(
    works: dict[str, Any],
    costs_of: dict[str, tuple],
    rounds_of: dict[str, Rounds],
    cpus: Sequence[int] = SPEEDUP_CPUS,
) -> list[dict[str, Any]]:
    """A row per workload (an Atari game each), CPU count and design, plus a slow_node row
    per design at each CPU count: `speedup` over one 18-CPU machine and the two bounds; every
    generation with the loop's rounds after its map (`rounds_of`: the split, the tell and the
    budget's checkpoints)."""
    rows = []
    for name, work in works.items():
        base, _, game = name.partition("/")
        costs, upd = costs_of[base]
        rounds = rounds_of[base]
        gens = work["episodes"]
        batch = int(work["population"])  # first_to_finish: the batch's tasks

        greedy_18 = _mean_time(greedy_makespan, gens, BASE_CPUS)
        lpt_18 = _mean_time(lpt_makespan, gens, BASE_CPUS)
        first = functools.partial(first_bound, batch=batch)
        first_18 = _mean_time(first, gens, BASE_CPUS)
        for design in DESIGNS:
            base_s = float(
                np.mean(
                    [
                        generation_s(design, BASE_CPUS, e, costs, upd, False, rounds, batch)
                        for e in gens
                    ]
                )
            )
            for n in cpus:
                bound_greedy = greedy_18 / _mean_time(greedy_makespan, gens, n)
                bound_lpt = lpt_18 / _mean_time(lpt_makespan, gens, n)
                free_first = first_18 / _mean_time(first, gens, n)
                for slow in (False, True):
                    t = float(
                        np.mean(
                            [
                                generation_s(design, n, e, costs, upd, slow, rounds, batch)
                                for e in gens
                            ]
                        )
                    )
                    row = {
                        "workload": base,
                        "game": game or None,
                        "cpus": n,
                        "design": design,
                        "slow_node": slow,
                        "seconds_per_generation": t,
                        "seconds_on_18": base_s,
                        "speedup": base_s / t,
                        "bound_greedy": bound_greedy,
                        "bound_lpt": bound_lpt,
                        "free_first": free_first,
                    }
                    if n == 1440:
                        row["meets_aim"] = row["speedup"] >= AIM_SPEEDUP_1440
                    rows.append(row)
                    print(
                        f"[speedup] {name:24} {n:>6} {design:24} slow {slow!s:5}: "
                        f"{row['speedup']:6.1f} (greedy {bound_greedy:6.1f}, "
                        f"lpt {bound_lpt:6.1f}), {t:.3f} s",
                        flush=True,
                    )
    return rows
