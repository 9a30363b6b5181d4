"""The projection of experiments/ray_scaling.py and its printed tables: the driver's model
fitted to the measured figures (docs/scaling.md), per-generation wall time, throughput and the
1-billion-frame budget at 2, 720 and 1,440 CPUs and where the driver saturates."""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from experiments.ray_scaling_measure import CPUS, DIM

PAPER_FRAMES = 1_000_000_000  # the paper's Atari budget (§4.2; conf/budget/paper.yaml)
PAPER_EVAL = 50  # evaluation episodes per generation at the paper's population (1%)


# --- the projection ---------------------------------------------------------------------------


@dataclass(frozen=True)
class DriverModel:
    """The driver's seconds per generation on N CPUs (one actor each), from measured figures:
    per task what map cost at `actors` actors, plus ray.wait's growth from `actors` calls in
    flight to N; per actor what the tell broadcast cost."""

    per_task_s: float
    per_actor_s: float
    wait_per_call_s: float
    actors: int

    def seconds(self, tasks: int, cpus: int) -> float:
        per_task = self.per_task_s + self.wait_per_call_s * (cpus - self.actors)
        return per_task * tasks + self.per_actor_s * cpus


def driver_model(rows: list[dict[str, Any]], waits: list[dict[str, Any]], cpu: str) -> DriverModel:
    """From the 0 ms row with the most actors and the largest population (the paper's), on
    `cpu`: "cpu" (the driver process, every thread: a driver with one core) or "main" (its
    main thread alone: Ray's threads on other cores of the driver's machine)."""
    zero = [r for r in rows if r["work_ms"] == 0 and r["kind"] == "view"]
    best = max(zero, key=lambda r: (r["actors"], r["population"]))
    slope = np.polyfit([w["calls"] for w in waits], [w["wait_s"] for w in waits], 1)[0]
    return DriverModel(
        best[f"map_{cpu}_s"] / best["tasks"],
        best[f"tell_{cpu}_s"] / best["actors"],
        float(slope),
        best["actors"],
    )


def project(
    model: DriverModel, update_s: float, population: int, frames_ep: float, per_core: float
) -> list[dict[str, Any]]:
    """T_gen(N) = max(T_share(N), T_driver(N)) + T_update on N CPUs, one actor each, where
    T_share = ceil(tasks / N) episodes of frames_ep / per_core seconds (the busiest worker)."""
    tasks = population + PAPER_EVAL
    episode_s = frames_ep / per_core

    def row(cpus: int, label: str) -> dict[str, Any]:
        share = math.ceil(tasks / cpus) * episode_s
        drive = model.seconds(tasks, cpus)
        gen = max(share, drive) + update_s
        gens = PAPER_FRAMES / (population * frames_ep)
        return {
            "cpus": cpus,
            "label": label,
            "share_s": share,
            "driver_s": drive,
            "update_s": update_s,
            "gen_s": gen,
            "frames_per_s": population * frames_ep / gen,
            "ideal_frames_per_s": cpus * per_core,
            "generations": gens,
            "budget_min": gens * gen / 60,
        }

    # where the driver saturates: the first N whose driver time reaches the episodes' time
    saturation = next(
        (n for n in range(2, 100_000) if model.seconds(tasks, n) >= tasks * episode_s / n), None
    )
    out = [row(2, ""), row(720, "paper, Atari"), row(1440, "paper, Humanoid")]
    if saturation:
        out.append(row(saturation, "driver saturates"))
    return sorted(out, key=lambda r: r["cpus"])


# --- printing ---------------------------------------------------------------------------------


def print_tables(
    rows: list[dict[str, Any]],
    starts: list[dict[str, Any]],
    waits: list[dict[str, Any]],
    updates: list[dict[str, Any]],
    args: argparse.Namespace,
) -> dict[str, Any]:
    ms = 1e3
    print("\nMEASURED: the ray backend's driver, stand-in workers (medians per generation, ms)")
    print(
        " kind actors   pop tasks work | map_ms tell_ms gen_ms | driver cpu: map tell | "
        "main: map tell | us/task us/actor | actors_cpu ray_cpu | bytes/worker formula"
    )
    for r in rows:
        formula = 407 * r["tasks"] / r["actors"] + 12 * r["population"] + 441
        print(
            f"{r['kind']:>5} {r['actors']:>6} {r['population']:>5} {r['tasks']:>5} "
            f"{r['work_ms']:>4g} | {r['map_s'] * ms:>6.1f} {r['tell_s'] * ms:>7.1f} "
            f"{r['gen_s'] * ms:>6.1f} | {r['map_cpu_s'] * ms:>15.1f} {r['tell_cpu_s'] * ms:>4.1f} "
            f"| {r['map_main_s'] * ms:>9.1f} {r['tell_main_s'] * ms:>4.1f} "
            f"| {r['map_cpu_s'] / r['tasks'] * 1e6:>7.0f} "
            f"{r['tell_cpu_s'] / r['actors'] * 1e6:>8.0f} | {r['actor_cpu_s'] * ms:>10.0f} "
            f"{r['daemon_cpu_s'] * ms:>7.0f} | {r['bytes_per_worker']:>12,.0f} {formula:>7,.0f}"
        )
    print(f"\nMEASURED: actor start (make_backend, actors of {CPUS / max(args.actors):g} CPU)")
    for s in starts:
        print(
            f"{s['actors']:>6} actors: {s['start_s']:.1f} s, per actor RSS {s['rss_mb']:.0f} MB,"
            f" USS {s['uss_mb']:.0f} MB"
        )
    print("\nMEASURED: ray.wait(num_returns=1) over the calls in flight, in the driver")
    for w in waits:
        print(
            f"{w['calls']:>6} calls: {w['wait_s'] * 1e6:6.0f} us (fastest {w['min_s'] * 1e6:.0f})"
        )
    print(f"\nMEASURED: the ES update (strategy.tell), {DIM:,} parameters, 250M table, numpy")
    for u in updates:
        print(
            f"population {u['population']:>5}: tell {u['tell_s'] * ms:8.1f} ms, of which the "
            f"weighted noise sum {u['gradient_s'] * ms:8.1f} ms (median of {u['reps']})"
        )
    paper = max(updates, key=lambda u: u["population"])
    print(
        f"\nPROJECTED (the model of docs/scaling.md): population {paper['population']:,} + "
        f"{PAPER_EVAL} eval episodes, {args.frames_per_episode:,.0f} frames per episode, "
        f"{args.frames_per_core_s:,.0f} frames/s per CPU, the update {paper['tell_s']:.2f} s"
    )
    summary: dict[str, Any] = {}
    for cpu, what in (("cpu", "driver process, all threads"), ("main", "main thread only")):
        model = driver_model(rows, waits, cpu)
        print(
            f"\ndriver = {what}: {model.per_task_s * 1e6:.0f} us per task (map, "
            f"{model.actors} actors) + {model.wait_per_call_s * 1e9:.0f} ns per task per further "
            f"call in flight (ray.wait), {model.per_actor_s * 1e6:.0f} us per actor (tell)"
        )
        print(
            "  CPUs  share_s driver_s update_s  gen_s   frames/s  ideal frames/s  generations  "
            "1B frames (min)"
        )
        projected = project(
            model,
            paper["tell_s"],
            paper["population"],
            args.frames_per_episode,
            args.frames_per_core_s,
        )
        for p in projected:
            print(
                f"{p['cpus']:>6} {p['share_s']:>8.2f} {p['driver_s']:>8.2f} "
                f"{p['update_s']:>8.2f} {p['gen_s']:>6.2f} {p['frames_per_s']:>10,.0f} "
                f"{p['ideal_frames_per_s']:>15,.0f} {p['generations']:>12.1f} "
                f"{p['budget_min']:>16,.1f}  {p['label']}"
            )
        summary[cpu] = {"driver_model": model.__dict__, "projected": projected}
    return summary
