"""The cluster model's workloads: episode CPU times drawn from the committed runs' logs.

  atari_paper  the `paper` budget (conf/budget/paper.yaml): 5,000 episodes + 50
               evaluations a generation, the A3C FF network's 1,005,670 parameters; episode
               lengths measured at the `paper` budget's episode settings (its fixed 5,000-step
               cap) in the committed runs/bench/lengths/<Game>/seed=0 (budget=paper_lengths: 3
               generations of 100 members from the seed's theta), for Pong, Breakout, Seaquest
               and Space Invaders
  humanoid     the reference's Humanoid batch (openai/evolution-strategies-starter,
               configurations/humanoid.json: at least 10,000 episodes and 1e5 timesteps, eval_prob
               0.003), 159,505 parameters; the mean lengths of a run that walks,
               runs/results/humanoid_walk/Humanoid/seed=0, every generation of it, spread by a
               stated CV (its log has no quantiles)

A generation's lengths become CPU seconds by the workers' CPU time the same log measured
(Atari: progress.csv cpu_s over the generation's agent steps, per game) or by the measured
rate of humanoid.json's network (docs/mujoco.md).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

ROOT = Path(__file__).resolve().parents[1]
SEED = 0
ATARI_DIM, HUMANOID_DIM = 1_005_670, 159_505  # run.json n_params of Pong and of Humanoid
HUMANOID_STEPS_PER_S = 2950.0  # docs/mujoco.md: one process, whole run_episode calls
LENGTH_GAMES = ("Pong", "Breakout", "Seaquest", "SpaceInvaders")  # runs/bench/lengths/<Game>/seed=0
HUMANOID_WALK = "runs/results/humanoid_walk/Humanoid/seed=0/progress.csv"
HUMANOID_LENGTH_CV = 0.5  # stated: the top of 0.3-0.5, the spread read in Atari generations


def measured_lengths(row: pd.Series, n: int, rng: np.random.Generator) -> np.ndarray:
    """n episode lengths (steps) like one logged generation: drawn from the piecewise-linear
    inverse of its logged quantiles (progress.csv pop_length_min ... pop_length_max), so a
    generation whose episodes are half cut at the cap keeps half of them at the cap."""
    from es_atari.core.runlog import LENGTH_QUANTILES

    points = [float(row[c]) for c in LENGTH_QUANTILES]
    return np.interp(rng.random(n), list(LENGTH_QUANTILES.values()), points)


def gamma_lengths(rng: np.random.Generator, n: int, mean: float, cv: float, cap: float):
    shape = 1.0 / max(cv, 1e-3) ** 2
    return np.clip(rng.gamma(shape, mean / shape, size=n), 1.0, cap)


def read_log(path: Path) -> pd.DataFrame:
    d = pd.read_csv(path)
    steps = d.steps.diff().fillna(d.steps.iloc[0])
    d["frames_per_step"] = d.frames.diff().fillna(d.frames.iloc[0]) / steps
    d["cpu_s_per_step"] = d["cpu_s"] / steps if "cpu_s" in d else np.nan  # not logged before
    return d


def workloads(samples: int) -> dict[str, Any]:
    """Per workload: `samples` generations of episode CPU times, and where they came from."""
    rng = np.random.default_rng(SEED)
    out: dict[str, Any] = {}
    for game in LENGTH_GAMES:
        path = ROOT / f"runs/bench/lengths/{game}/seed=0/progress.csv"
        log = read_log(path)
        gens = []
        for _ in range(samples):
            row = log.iloc[int(rng.integers(len(log)))]
            gens.append(measured_lengths(row, 5050, rng) * row.cpu_s_per_step)
        out[f"atari_paper/{game}"] = {
            "episodes": gens,
            "population": 5000,
            "dim": ATARI_DIM,
            "source": [str(path.relative_to(ROOT))],
            "lengths_source": [str(path.relative_to(ROOT))],
            "cpu_s_per_step": float(log.cpu_s_per_step.mean()),
            "episode_cap": int(log.episode_cap.iloc[0]),
            "assumption": "per generation, a logged row drawn at random: 5,050 lengths from the "
            "piecewise-linear inverse of its logged length quantiles (min, p10, median, p90, "
            "max) at the paper budget's cap; seconds = steps x that generation's workers' CPU "
            "seconds per agent step (cpu_s / steps, this machine's cores)",
        }
    walk = ROOT / HUMANOID_WALK
    log = read_log(walk)
    gens = []
    for _ in range(samples):
        row = log.iloc[int(rng.integers(len(log)))]
        mean = float(row.pop_length_mean)
        n = max(10_000, math.ceil(1e5 / mean))  # humanoid.json: both minima (es.py run_master)
        n += round(0.003 * n)  # eval_prob 0.003
        lengths = gamma_lengths(rng, n, mean, HUMANOID_LENGTH_CV, float(row.episode_cap))
        gens.append(lengths / HUMANOID_STEPS_PER_S)
    out["humanoid"] = {
        "episodes": gens,
        "population": 10_000,
        "dim": HUMANOID_DIM,
        "source": [HUMANOID_WALK, "docs/mujoco.md"],
        "lengths_source": [HUMANOID_WALK],
        "steps_per_core_s": HUMANOID_STEPS_PER_S,
        "assumption": "per generation, a logged row of a run that walks drawn at random (its "
        "whole run, the falling generations too): lengths gamma with its pop_length_mean and a "
        f"stated CV of {HUMANOID_LENGTH_CV} (its log has no length quantiles), cut at its "
        "1,000-step limit; 10,000 episodes (the reference's 1e5 timesteps is the smaller "
        "minimum) + 0.3% evaluations; seconds at humanoid.json's 256-256 network's steps/s",
    }
    return out


def checkpoint_every(budget: str) -> int:
    """Generations between checkpoints in the budget a workload stands for (its conf file)."""
    from omegaconf import OmegaConf

    return int(OmegaConf.load(ROOT / f"conf/budget/{budget}.yaml").checkpoint.every)


BUDGETS = {"atari_paper": "paper", "humanoid": "humanoid_paper"}  # each workload's budget


def tell_message(population: int, dim: int) -> tuple:
    """The tell a generation of `population` broadcasts (a call, its noise indices and
    returns), for measuring the broadcast of a workload's size."""
    rng = np.random.default_rng(SEED)
    pairs = population // 2
    indices = rng.integers(0, 250_000_000 - dim, size=pairs, dtype=np.int64)
    return ("nothing", 0, indices, rng.normal(size=(pairs, 2)))
