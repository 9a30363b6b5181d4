"""`make bench` / `python -m es_atari.bench`: how close training runs to the emulator's speed.

Measured in one run, on one game, seed and process count (defaults: Pong, seed 0, one process
per core), printed as a table and written as JSON:

  ceiling        the bare emulator with the project's preprocessing and random actions, in 1
                 process and in N processes at once (frames/s);
  policy cost    microseconds per agent step of the policy forward (VBN folded in), for the
                 numba incremental kernel, the torch folded forward and the unfolded torch
                 network with VBN applied per step; and the per-episode VBN + folding cost;
  training       ES at the `local` budget's settings with 1 worker and with N workers, frames/s
                 counted as progress.csv counts them, over steady generations (the first is
                 skipped: it includes the kernels' compilation on a cold cache);
  ratios         training / ceiling at the same process count, and N workers / 1 worker;
  update cost    one ES update at the `paper` budget's population (5,000 episodes, the full
                 network, its 250M noise table), against the wall time of a generation at that
                 population estimated from the measured frames per episode and training throughput;
                 and on N workers: each computing all of it, against the gradient computed once
                 between them (es_atari/bench_update.py);
  memory         peak total RSS and PSS of the training process tree, and the noise table's
                 mapping in each worker: resident in each, but counted once in PSS (one copy).

Where the time goes is printed as an accounting of the N-worker run (emulation, policy steps,
VBN per episode, the rest), from the costs measured above.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import platform
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np
import pandas as pd

from es_atari.bench_update import measure_machine_update, measure_update
from es_atari.core import runlog
from es_atari.core.config import Config, compose, hydra_value, to_config
from es_atari.core.procmem import TreeSampler

if TYPE_CHECKING:
    from es_atari.atari.games import Game

# The paper's throughput (Salimans et al. 2017, §4.2): 1 billion frames of one Atari game in
# about one hour on 720 CPUs.
PAPER_FRAMES_PER_CPU_S = 1e9 / (720 * 3600)


@dataclass(frozen=True)
class CeilingTask:
    seconds: float
    seed: int


class CeilingWorker:
    """The bare emulator with the project's preprocessing, playing random actions."""

    def __init__(self, config: Config, ale_id: str) -> None:
        from es_atari.atari.replica import make_env

        self.env, self.noop_max = make_env(config, ale_id), config.env.noop_max

    def run(self, task: CeilingTask) -> tuple[int, float]:
        from es_atari.atari.env import noop_counts

        env, rng = self.env, np.random.default_rng(task.seed)
        env.reset(int(noop_counts(rng, 1, self.noop_max)[0]))
        frames, start = 0, time.perf_counter()
        while time.perf_counter() - start < task.seconds:
            for _ in range(100):
                _, _, done = env.step(int(rng.integers(env.n_actions)))
                if done:
                    frames += env.episode_frames
                    env.reset(int(noop_counts(rng, 1, self.noop_max)[0]))
        return frames + env.episode_frames, time.perf_counter() - start


def measure_ceiling(
    config: Config, ale_id: str, processes: int, seconds: float
) -> dict[str, float]:
    from es_atari.core.backends import make_backend

    factory = functools.partial(CeilingWorker, config, ale_id)
    backend = make_backend("pool", factory, processes)
    try:
        one = backend.map([CeilingTask(seconds, 0)])[0]
        many = backend.map([CeilingTask(seconds, i) for i in range(processes)])
    finally:
        backend.close()
    return {
        "frames_per_s_1": one[0] / one[1],
        f"frames_per_s_{processes}": sum(f / t for f, t in many),
    }


def measure_policy(config: Config, ale_id: str, steps: int) -> dict[str, float]:
    from es_atari.atari.replica import freeze, make_env, make_policy
    from es_atari.atari.rollout import collect_reference_batch
    from es_atari.core.threads import pin_threads

    pin_threads()
    env, pol = make_env(config, ale_id), config.policy
    batch, _ = collect_reference_batch(
        env,
        pol.reference_batch_size,
        pol.reference_keep_prob,
        np.random.default_rng(0),
        config.env.noop_max,
    )
    policy = make_policy(config, env.n_actions)
    policy.set_reference_batch(batch)
    rng = np.random.default_rng(0)
    noise = rng.standard_normal(policy.num_params).astype(np.float32)
    theta = policy.init_theta(0) + np.float32(config.es.sigma) * noise
    frozen = freeze(policy, theta, config)  # compiles (or loads) the numba kernels
    obs = env.reset(3)
    trajectory: list[np.ndarray] = []
    while len(trajectory) < steps:
        obs, _, done = env.step(frozen.act(obs))  # the policy's own play, as in training
        trajectory.append(obs.copy())
        if done:
            obs = env.reset(3)
    out: dict[str, float] = {}
    for name, forward in (("numba_us", "numba"), ("torch_folded_us", "torch")):
        frozen = policy.freeze(theta, forward, pol.refresh_every)
        start = time.perf_counter()
        for o in trajectory:
            frozen.act(o)
        out[name] = (time.perf_counter() - start) / len(trajectory) * 1e6
    stats = policy.vbn_stats(theta)
    sample = trajectory[: min(300, len(trajectory))]
    start = time.perf_counter()
    for o in sample:
        int(policy.logits(theta, o[None], stats).argmax())
    out["torch_unfolded_us"] = (time.perf_counter() - start) / len(sample) * 1e6
    start = time.perf_counter()
    for _ in range(10):
        freeze(policy, theta, config)
    out["freeze_ms"] = (time.perf_counter() - start) / 10 * 1e3
    out["n_params"] = policy.num_params
    return out


def measure_training(
    base: tuple[str, ...], workers: int, generations: int, run_root: Path, noise_file: str
) -> dict[str, Any]:
    from es_atari.core.loop import train

    cfg = compose(
        [*base, "backend=pool", f"backend.workers={workers}", f"budget.generations={generations}"]
    )
    sampler = TreeSampler(noise_file)
    sampler.start()
    run_dir = train(cfg, run_root / f"workers{workers}")
    sampler.stop()
    df = pd.read_csv(run_dir / runlog.PROGRESS_FILE)
    steady = df.iloc[1:]  # generation 0 includes compiling the kernels on a cold cache
    frames = df["frames"].diff().fillna(df["frames"]).iloc[steady.index]
    steps = df["steps"].diff().fillna(df["steps"]).iloc[steady.index]
    episodes = df["episodes"].diff().fillna(df["episodes"]).iloc[steady.index]
    seconds = steady["generation_s"].sum()
    return {
        "frames_per_s": float(frames.sum() / seconds),
        "frames_per_s_by_generation": [float(x) for x in steady["frames_per_s"]],
        "generations_measured": len(steady),
        "frames_measured": int(frames.sum()),
        "steps_measured": int(steps.sum()),
        "episodes_measured": int(episodes.sum()),
        "seconds_measured": float(seconds),
        "frames_per_episode": float(frames.sum() / episodes.sum()),
        "busy_frac": float(steady["busy_frac"].mean()),
        "bytes_per_worker": float(steady["bytes_per_worker"].mean()),
        "peak_rss_bytes": sampler.peak_rss,
        "peak_pss_bytes": sampler.peak_pss,
        "noise_mappings": sampler.noise_maps,
        "theta_sha256_last": str(df["theta_sha256"].iloc[-1]),
    }


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """--workers and --generations, shared by both benchmarks."""
    parser.add_argument("--workers", type=int, default=None, help="default: one per core")
    parser.add_argument(
        "--generations", type=int, default=6, help="training generations per run (first skipped)"
    )


def worker_count(args: argparse.Namespace) -> int | None:
    """--workers (default: one per core), or None after a one-line error for a bad count."""
    from es_atari.core.config import default_workers

    workers = default_workers() if args.workers is None else args.workers
    for flag, value, least in (("--workers", workers, 1), ("--generations", args.generations, 2)):
        if value < least:
            print(
                f"error: {flag} {value} is invalid; valid: an integer >= {least}", file=sys.stderr
            )
            return None
    return workers


def _other_kind(overrides: list[str]) -> str | None:
    """The first override that picks a kind other than Atari (its `kind=` or `env=`)."""
    for override in overrides:
        key, _, value = override.partition("=")
        if key.lstrip("+~") in ("kind", "env") and value != "atari":
            return override
    return None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--game", default="Pong", help="shorthand for the override game=...")
    add_run_arguments(parser)
    parser.add_argument("--ceiling-seconds", type=float, default=10.0)
    parser.add_argument("--policy-steps", type=int, default=2000)
    parser.add_argument("--out", default=None, help="JSON path (default: runs/bench/<game>.json)")
    parser.add_argument(
        "overrides",
        nargs="*",
        help="Hydra overrides of the training runs' config (default: budget=local seed=0), "
        "e.g. es.population=60",
    )
    args = parser.parse_args(argv)

    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    from es_atari.core.config import ConfigError
    from es_atari.core.noise import ensure_table, table_path
    from es_atari.core.validation import validate

    other = _other_kind(args.overrides)
    if other:  # another kind's run has its own benchmark
        print(
            f"error: {other} is not for this benchmark, which measures Atari games; valid: "
            "kind=atari (the default); MuJoCo's: make bench-mujoco TASK=<task>",
            file=sys.stderr,
        )
        return 2
    base = ("budget=local", "seed=0", f"game={hydra_value(args.game)}", *args.overrides)
    try:
        config = to_config(compose(base))
        game = cast("Game", validate(config))  # an Atari game: this benchmark's only kind
        # the `paper` budget as configured: the user's overrides are for the training runs
        paper = to_config(compose(["budget=paper", "seed=0", f"game={hydra_value(args.game)}"]))
    except (ConfigError, HydraException, OmegaConfBaseException) as e:
        print(f"error: {str(e).splitlines()[0]}", file=sys.stderr)
        return 2
    workers = worker_count(args)
    if workers is None:
        return 2
    out_path = Path(args.out or f"runs/bench/{game.slug}.json")
    noise = config.es.noise
    noise_file = str(ensure_table(noise.cache_dir, noise.size, noise.seed))
    population = config.es.population

    def say(msg: str) -> None:
        print(f"[bench] {msg}", flush=True)

    say(f"{game.name}, seed {config.seed}, {workers} process(es); ceiling ...")
    ceiling = measure_ceiling(config, game.ale_id, workers, args.ceiling_seconds)
    say("policy cost ...")
    policy = measure_policy(config, game.ale_id, args.policy_steps)
    training = {}
    with tempfile.TemporaryDirectory(prefix="es-bench-") as tmp:
        for n in sorted({1, workers}):
            say(f"training with {n} worker(s), {args.generations} generations of {population} ...")
            training[n] = measure_training(base, n, args.generations, Path(tmp), noise_file)
    paper_population = paper.es.population
    say(f"update at the paper's population ({paper_population:,} episodes) ...")
    paper_noise = paper.es.noise
    ensure_table(paper_noise.cache_dir, paper_noise.size, paper_noise.seed)
    n_params = int(policy["n_params"])  # an int, among the policy's float timings
    update = measure_update(paper, n_params, paper_population, reps=3)
    say(f"the same update on {workers} workers: each all of it (before), split (after) ...")
    machine = measure_machine_update(paper, n_params, paper_population, workers, reps=3)

    t1, tn = training[1], training[workers]
    c1, cn = ceiling["frames_per_s_1"], ceiling[f"frames_per_s_{workers}"]
    episode_frames = tn["frames_per_episode"]
    paper_generation_s = paper_population * episode_frames / tn["frames_per_s"] + update["update_s"]
    frame_us = 1e6 / c1  # one emulated, preprocessed frame in one process
    steps_per_episode = tn["steps_measured"] / tn["episodes_measured"]
    worker_s = workers * tn["seconds_measured"]
    accounting = {
        "emulation": tn["frames_measured"] * frame_us / 1e6 / worker_s,
        "policy_steps": tn["steps_measured"] * policy["numba_us"] / 1e6 / worker_s,
        "vbn_and_folding": tn["episodes_measured"] * policy["freeze_ms"] / 1e3 / worker_s,
    }
    accounting["evaluation_idle_update_other"] = 1 - sum(accounting.values())
    result = {
        "game": game.name,
        "ale_id": game.ale_id,
        "seed": config.seed,
        "overrides": list(base),
        "population": population,
        "workers": workers,
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "ceiling": ceiling,
        "policy": policy,
        "training": {str(k): v for k, v in training.items()},
        "ratios": {
            "training_over_ceiling_1": t1["frames_per_s"] / c1,
            f"training_over_ceiling_{workers}": tn["frames_per_s"] / cn,
            "scaling": tn["frames_per_s"] / t1["frames_per_s"],
            "per_core_over_paper": tn["frames_per_s"] / workers / PAPER_FRAMES_PER_CPU_S,
        },
        "update": {
            **update,
            "paper_generation_s_estimate": paper_generation_s,
            "fraction_of_generation": update["update_s"] / paper_generation_s,
            "machine": machine,
        },
        "accounting_of_worker_time": accounting,
        "steps_per_episode": steps_per_episode,
        "noise_table_file": str(table_path(noise.cache_dir, noise.size, noise.seed)),
        "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    out_path.parent.mkdir(parents=True, exist_ok=True)
    out_path.write_text(json.dumps(result, indent=2) + "\n")

    maps = tn["noise_mappings"]
    rows = [
        ("ceiling, 1 process (frames/s)", f"{c1:,.0f}"),
        (f"ceiling, {workers} processes (frames/s)", f"{cn:,.0f}"),
        ("policy step, numba incremental (us)", f"{policy['numba_us']:.1f}"),
        ("policy step, torch folded (us)", f"{policy['torch_folded_us']:.1f}"),
        ("policy step, torch unfolded VBN (us)", f"{policy['torch_unfolded_us']:.1f}"),
        ("VBN + folding per episode (ms)", f"{policy['freeze_ms']:.1f}"),
        ("training, 1 worker (frames/s)", f"{t1['frames_per_s']:,.0f}"),
        (f"training, {workers} workers (frames/s)", f"{tn['frames_per_s']:,.0f}"),
        ("training / ceiling, 1 process", f"{result['ratios']['training_over_ceiling_1']:.3f}"),
        (
            f"training / ceiling, {workers} processes",
            f"{result['ratios'][f'training_over_ceiling_{workers}']:.3f}",
        ),
        (f"scaling {workers} workers / 1", f"{result['ratios']['scaling']:.2f}x"),
        (
            f"per core / paper's {PAPER_FRAMES_PER_CPU_S:.0f} frames/s/CPU",
            f"{result['ratios']['per_core_over_paper']:.1f}x",
        ),
        ("worker busy fraction", f"{tn['busy_frac']:.3f}"),
        (f"ES update, {paper_population:,} episodes (s)", f"{update['update_s']:.2f}"),
        (
            f"  / generation at {paper_population:,} episodes",
            f"{result['update']['fraction_of_generation']:.4f}",
        ),
        (
            f"  on {workers} workers, each all of it / split (s)",
            f"{machine['before_s']:.2f} / {machine['after_s']:.2f}",
        ),
        (
            "peak RSS / PSS of the run (MB)",
            f"{tn['peak_rss_bytes'] / 2**20:,.0f} / {tn['peak_pss_bytes'] / 2**20:,.0f}",
        ),
        (
            "noise table in workers: RSS each / PSS sum (MB)",
            " + ".join(f"{m['rss'] / 2**20:.0f}" for m in maps)
            + f" / {sum(m['pss'] for m in maps) / 2**20:.0f}"
            if maps
            else "not mapped",
        ),
    ]
    width = max(len(r[0]) for r in rows)
    print()
    for name, value in rows:
        print(f"  {name:<{width}}  {value}")
    print("\n  where the workers' time goes (N-worker run):")
    for name, frac in accounting.items():
        print(f"    {name:<32} {frac:6.1%}")
    print(f"\n  written: {out_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
