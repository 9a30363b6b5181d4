"""What 10,000 CPUs need: the backend's pool per node (`after`, a static share per machine) and
the `after_dealers` design of the cluster model at 10,000 CPUs (556 machines of 18), over
populations and, for the dealers, dealer levels (a dealer per machine; and a second level, a
dealer per GROUP machines), against the aim: efficiency >= 0.9 x ideal_efficiency
with the driver, the broadcast and the update under 10% of a generation.

A population's episodes are drawn (with replacement, seeded) from the workload's first sampled
generation (+1% evaluations, as the workloads' own); the update's gradient is O(population x
dim), so its measured time is scaled by population / the measured population; the put tell
grows with the population (its fetch); the per-call costs are the measured ones."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from experiments import scaling_cluster as sc
from experiments import scaling_workloads as wl
from experiments.scaling_model import Costs, Update

CPUS = 10_000
POPULATIONS = {
    "atari_paper": (5_000, 10_000, 20_000, 50_000),
    "humanoid": (10_000, 20_000, 50_000, 100_000),
}
QUICK = {"atari_paper": (5_000,), "humanoid": (10_000,)}
GROUPS = (0, 24)  # 0: a dealer per machine only; 24: and one per 24 machines (24 of them)
SOURCES = {"atari_paper": "atari_paper/Pong", "humanoid": "humanoid"}
AIM, OVERHEAD = 0.9, 0.10


def meets(row: dict[str, Any]) -> bool:
    return row["efficiency"] >= AIM * row["ideal_efficiency"] and row["overhead_frac"] < OVERHEAD


def ten_thousand(
    cal: dict[str, Any], works: dict[str, Any], quick: bool = False, cpus: int = CPUS
) -> dict[str, Any]:
    """Rows per workload, population and dealer level, and the smallest setting that meets
    the aim (by population, then levels), or None."""
    out: dict[str, Any] = {
        "cpus": cpus,
        "machines": sc.layout_for(cpus).machines,
        "aim": {"efficiency_over_ideal": AIM, "overhead_frac_under": OVERHEAD},
    }
    for base, name in SOURCES.items():
        rng = np.random.default_rng(wl.SEED)
        measured = cal["update"][base]
        msg = cal["ray"]["broadcast"][base]
        first = works[name]["episodes"][0]
        pop0 = works[name]["population"]
        rows = []
        for pop in (QUICK if quick else POPULATIONS)[base]:
            scale = pop / pop0
            episodes = rng.choice(first, size=round(pop * len(first) / pop0))
            upd = sc.model_update(measured)
            upd = Update(upd.adam_s + (upd.full_s - upd.adam_s) * scale, upd.adam_s, upd.contention)
            costs = sc.model_costs(cal, base, msg["bytes"] * scale, sc.LATENCY_S)
            for design, group in (("after", 0), *((sc.DEALERS, g) for g in GROUPS)):
                pooled = design == "after"  # the backend's pool per node: a static share each
                layout = sc.layout_for(cpus)
                r = sc.simulate(design, layout, costs, upd, episodes, dealers=pooled, group=group)
                r.update(design=design, population=pop, group=group, levels=2 if group else 1)
                r["dealers"] = r["machines"] if "machines" in r else sc.layout_for(cpus).machines
                if group:
                    r["group_dealers"] = -(-sc.layout_for(cpus).machines // group)
                r["meets_aim"] = meets(r)
                rows.append(r)
                print(
                    f"[{cpus:,}] {base:12} P {pop:>7} {design:13} levels {r['levels']}: eff "
                    f"{r['efficiency']:.3f} (ideal {r['ideal_efficiency']:.3f}), overhead "
                    f"{r['overhead_frac']:.1%}, {r['seconds_per_generation']:.2f} s",
                    flush=True,
                )
        best = next((r for r in rows if r["meets_aim"]), None)
        by_eff = next((r for r in rows if r["efficiency"] >= AIM * r["ideal_efficiency"]), None)
        pick = ("design", "population", "levels", "group", "efficiency", "ideal_efficiency")
        pick += ("overhead_frac",)
        out[base] = {
            "rows": rows,
            "answer": {k: best[k] for k in pick} if best else None,
            "answer_efficiency_only": {k: by_eff[k] for k in pick} if by_eff else None,
        }
    return out


def variants(work: dict[str, Any], costs: Costs, upd: Update, game: str | None) -> list:
    """after_dealers at 1,440 CPUs (the first sample): with two ranges in flight only (the rule
    as first drawn), asking for a range more when low (the modelled design), and with a second
    level (a dealer per 9 machines above the machines' dealers)."""
    rows = []
    for label, kw in (
        ("two ranges in flight only", {"feed": 0.0}),
        ("and asks when low (after_dealers)", {}),
        ("and a dealer per 9 machines", {"group": 9}),
    ):
        r = sc.simulate(sc.DEALERS, sc.layout_for(1440), costs, upd, work["episodes"][0], **kw)
        rows.append(r | {"variant": label, "game": game} | kw)
    return rows


SCALES = (1.0, 0.5, 0.25, 0.1)  # the measured per-message CPU costs, times this
PER_MESSAGE = (
    "submit_s",
    "get_s",
    "chunk_task_s",
    "actor_call_s",
    "daemon_call_s",
    "bcast_submit_s",
    "bcast_get_s",
    "put_s",
    "ref_submit_s",
)


def cost_sensitivity(works: dict[str, Any], costs_of: dict[str, tuple], cpus: int = 1440) -> list:
    """Each design at `cpus` (the workload's first sample) with every per-message CPU cost (a
    Ray call's at the driver, a dealer, an actor and Ray's daemons) scaled down: what a call
    would have to cost for the aim. `costs_of[base]` is (Costs, Update) as measured."""
    rows = []
    for base, name in SOURCES.items():
        costs, upd = costs_of[base]
        episodes = works[name]["episodes"][0]
        for scale in SCALES:
            scaled = replace(costs, **{k: getattr(costs, k) * scale for k in PER_MESSAGE})
            for design, dealers in (("after", False), ("after", True), (sc.DEALERS, False)):
                r = sc.simulate(design, sc.layout_for(cpus), scaled, upd, episodes, dealers=dealers)
                label = sc.ONE_PER_ACTOR if design == "after" and not dealers else design
                keep = ("cpus", "efficiency", "ideal_efficiency", "overhead_frac")
                rows.append(
                    {k: r[k] for k in keep}
                    | {"workload": base, "design": label, "cost_scale": scale}
                    | {"meets_aim": meets(r), "driver_call_s": scaled.submit_s + scaled.get_s}
                )
    return rows


# Humanoid's steps an episode: 0 stands for the committed run's own lengths (its falls, about
# 110 steps); 1,000 is the time limit, where a walker's every episode ends.
EPISODE_STEPS = (0, 250, 500, 1000)
EPISODE_LENGTH_FIELDS = ("cpus", "seconds_per_generation", "efficiency", "ideal_efficiency")
EPISODE_LENGTH_FIELDS += ("overhead_frac", "update_s", "broadcast_s", "driver_s")


def episode_lengths(works: dict[str, Any], costs_of: dict[str, tuple], cpus: int = 1440) -> list:
    """Humanoid's batch (the first sample's number of episodes) on the pool per node at `cpus`,
    with every episode `steps` long (seconds at the measured steps/s per CPU): how long the
    episodes must be for the aim, the update and the broadcast being the same whatever the
    length (10,000 episodes a generation from 10 steps an episode on)."""
    costs, upd = costs_of["humanoid"]
    first = works["humanoid"]["episodes"][0]
    rows = []
    for steps in EPISODE_STEPS:
        episodes = (
            np.asarray(first)
            if steps == 0
            else np.full(len(first), steps / wl.HUMANOID_STEPS_PER_S)
        )
        r = sc.simulate("after", sc.layout_for(cpus), costs, upd, episodes, dealers=True)
        mean_steps = float(np.mean(episodes) * wl.HUMANOID_STEPS_PER_S)
        rows.append(
            {k: r[k] for k in EPISODE_LENGTH_FIELDS}
            | {"episode_steps": steps or None, "mean_episode_steps": mean_steps}
            | {"episodes": len(first), "meets_aim": meets(r)}
        )
    return rows
