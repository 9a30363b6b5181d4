"""What the cluster model reports: per workload, its rows at every CPU count and design, where
its episodes and costs came from, and the sweeps (experiments/scaling_sweep.py); then the figure
and the summary lines of a result."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from experiments.scaling_cluster import LATENCY_S, model_costs, model_update, rows_for
from experiments.scaling_model import Costs, Rounds, Update
from experiments.scaling_speedup import speedup_rows
from experiments.scaling_sweep import cost_sensitivity, episode_lengths, ten_thousand, variants
from experiments.scaling_workloads import BUDGETS, checkpoint_every, workloads


def report(
    cal: dict[str, Any], samples: int, cpus: Sequence[int], sweep: bool = True
) -> dict[str, Any]:
    works = workloads(samples)
    out: dict[str, Any] = {"workloads": {}, "sources": {}}
    costs_of: dict[str, tuple[Costs, Update]] = {}  # each workload's measured costs
    for name, work in works.items():
        base = name.split("/")[0]
        upd = model_update(cal["update"][base])
        msg = cal["ray"]["broadcast"][base]
        costs = model_costs(cal, base, msg["bytes"], LATENCY_S)
        costs_of.setdefault(base, (costs, upd))
        game = name.split("/")[1] if "/" in name else None
        rows = rows_for(work, costs, upd, cpus)
        deal = rows_for(work, costs, upd, cpus, dealers=True)
        for r in (*rows, *deal):
            if game:
                r["game"] = game
        out["workloads"].setdefault(base, []).extend(rows + deal)
        out["sources"][name] = {k: v for k, v in work.items() if k != "episodes"} | {
            "mean_episode_s": float(np.mean([np.mean(e) for e in work["episodes"]])),
            "max_episode_s": float(np.mean([np.max(e) for e in work["episodes"]])),
            "episodes_per_generation": len(work["episodes"][0]),
        }
        out["sources"][name]["costs"] = costs.__dict__
        out["sources"][name]["update"] = upd.__dict__
        if 1440 in cpus:
            out.setdefault("dealer_variants", {}).setdefault(base, []).extend(
                variants(work, costs, upd, game)
            )
    for key, n in (("ten_thousand", 10_000), ("at_1440", 1440)):  # populations, dealers
        out[key] = ten_thousand(cal, works, quick=samples == 1, cpus=n) if sweep else {}
    on_1440 = sweep and 1440 in cpus  # the sweeps at 1,440 CPUs beside the `at_1440` above
    out["cost_sensitivity"] = cost_sensitivity(works, costs_of) if on_1440 else []
    out["humanoid_episode_lengths"] = episode_lengths(works, costs_of) if on_1440 else []
    out["speedup"] = speedup_rows(works, costs_of, rounds_of(cal)) if sweep else []
    return out


def speedup_only(cal: dict[str, Any], samples: int) -> dict[str, Any]:
    """The `speedup` rows alone, from the same workloads and measured costs as `report`'s."""
    works = workloads(samples)
    costs_of: dict[str, tuple[Costs, Update]] = {}
    for name in works:
        base = name.split("/")[0]
        msg = cal["ray"]["broadcast"][base]
        costs = model_costs(cal, base, msg["bytes"], LATENCY_S)
        costs_of.setdefault(base, (costs, model_update(cal["update"][base])))
    return {"speedup": speedup_rows(works, costs_of, rounds_of(cal))}


def rounds_of(cal: dict[str, Any]) -> dict[str, Rounds]:
    """Each workload's rounds after the map, as the loop plays them on node pools: the split
    and the tell in one round (es_atari/core/backends/ray.py split_then_broadcast), and its
    budget's checkpoints at the replica's measured save (measured now where the calibration is
    from before it was)."""
    if "checkpoint_s" not in cal:
        from experiments.scaling_files import measure_checkpoints

        cal["checkpoint_s"] = measure_checkpoints()
    return {
        base: Rounds(False, checkpoint_every(budget), cal["checkpoint_s"][base])
        for base, budget in BUDGETS.items()
    }


def figure(result: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), sharey=True)
    for ax, (name, rows) in zip(axes, result["workloads"].items(), strict=True):
        games = sorted({r.get("game") for r in rows}, key=str)
        for g, style in zip(games, ("-", "--"), strict=False):
            sel = [r for r in rows if r.get("game") == g]
            tag = f" ({g})" if g else ""
            for design, color in (
                ("before", "tab:red"),
                ("after_one_replica_per_actor", "tab:blue"),
                ("after", "tab:green"),
                ("after_dealers", "tab:purple"),
            ):
                pts = [r for r in sel if r["design"] == design]
                ax.plot(
                    [r["cpus"] for r in pts],
                    [r["efficiency"] for r in pts],
                    style,
                    color=color,
                    marker="o",
                    label=(design if design != "after" else "after (a pool per node)") + tag,
                )
            pts = [r for r in sel if r["design"] == "after"]
            ax.plot(
                [r["cpus"] for r in pts],
                [r["ideal_efficiency"] for r in pts],
                style,
                color="k",
                label="ideal" + tag,
            )
        ax.set_xscale("log")
        ax.set_title(name)
        ax.set_xlabel("CPUs (18 per machine)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[0].set_ylabel("efficiency: episode CPU / (CPUs x generation)")
    fig.suptitle("Projected, not measured: the model of experiments/scaling_model.py", fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def summary(result: dict[str, Any]) -> None:
    for name, rows in result["workloads"].items():
        for r in rows:
            print(
                f"{name:12} {r.get('game') or '':10} {r['cpus']:>6} {r['design']:27} "
                f"{r['seconds_per_generation']:8.3f} s  eff {r['efficiency']:.3f}  "
                f"ideal {r['ideal_efficiency']:.3f}  overhead {r['overhead_frac']:.1%}"
            )
    for key, cpus in (("at_1440", "1,440"), ("ten_thousand", "10,000")):
        for base, sweep in result.get(key, {}).items():
            if isinstance(sweep, dict) and "answer" in sweep:
                answer = sweep["answer"] or "no setting swept meets the aim"
                print(f"{cpus} CPUs, {base}: {answer}")
    for r in result.get("humanoid_episode_lengths", []):
        print(
            f"{r['cpus']:,} CPUs, humanoid, episodes of {r['mean_episode_steps']:,.0f} steps: eff "
            f"{r['efficiency']:.3f} (ideal {r['ideal_efficiency']:.3f}), overhead "
            f"{r['overhead_frac']:.1%}, meets the aim: {r['meets_aim']}"
        )
    for r in result.get("speedup", []):
        if r["cpus"] == 1440:
            print(
                f"speedup 18 -> 1,440 CPUs, {r['workload']} {r['game'] or ''} {r['design']}"
                f"{' (a node 5% slower)' if r['slow_node'] else ''}: {r['speedup']:.1f} "
                f"(greedy {r['bound_greedy']:.1f}, LPT {r['bound_lpt']:.1f}; aim 72)"
            )
    for v in result["validation"]:
        print(
            f"validation {v['actors']:>2} actors of {v.get('replicas_per_actor', 1)} on "
            f"{v['nodes']} nodes: {v['measured_s']:.2f} "
            f"measured, {v['predicted_s']:.2f} predicted ({v['error']:+.0%})"
        )
