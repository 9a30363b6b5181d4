"""`python -m experiments.pair_noise RUN_DIR [--checkpoint NPZ] [--pairs 20] [--out FILE]`

How much of an antithetic pair's return difference d = F(theta + sigma eps) - F(theta - sigma
eps) is the perturbation's doing, and how much the episode's start? ES's gradient weighs each
noise slice by its pair's rank difference, which follows d; the part of d that changes when only
the no-op count at reset changes is noise. This plays, from one ES
state of a run (its newest checkpoint by default), `--pairs` random noise slices, each member
(theta + sigma eps, theta - sigma eps) twice under each of the two `es.pair_starts` settings:

  * shared: one no-op draw per pair and repeat, both members start from it;
  * independent: a draw per member, as the reference code does.

It reports, for each setting, the correlation across pairs between the return differences of
the two repeats (the repeatable share of d's variance), d's variance, and, over all episodes,
the spread of one member's returns between its 4 episodes against the spread between members.
Episodes are capped at the run's training cap (`es.episode_cap.initial` agent steps). Writes
the raw returns and the figures as JSON (default: RUN_DIR/pair_noise.json; nothing is
overwritten) and prints them.
"""

from __future__ import annotations

import argparse
import functools
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from es_atari.atari.env import noop_counts
from es_atari.atari.replica import AtariTask
from es_atari.core import checkpoint, runlog

SETTINGS = ("shared", "independent")
REPEATS = 2


class PairNoiseError(RuntimeError):
    """Bad input; the message is one line."""


def jobs_for(
    indices: np.ndarray, rng: np.random.Generator, noop_max: int, step_cap: int, generation: int
) -> list[AtariTask]:
    """Per pair, per repeat: (shared +, shared -, independent +, independent -); member 0 plays
    theta + sigma eps and member 1 theta - sigma eps."""
    jobs = []
    for index in indices:
        for _ in range(REPEATS):
            shared, plus, minus = (int(n) for n in noop_counts(rng, 3, noop_max))
            for member, noops in ((0, shared), (1, shared), (0, plus), (1, minus)):
                jobs.append(AtariTask(generation, member, int(index), noops, step_cap))
    return jobs


def summarise(returns: np.ndarray) -> dict[str, Any]:
    """`returns[pair, repeat, setting, sign]` -> the figures the module docstring names."""
    out: dict[str, Any] = {}
    for s, setting in enumerate(SETTINGS):
        d = returns[:, :, s, 0] - returns[:, :, s, 1]
        out[setting] = {
            "repeat_correlation": float(np.corrcoef(d[:, 0], d[:, 1])[0, 1]),
            "difference_variance": float(d.var(ddof=1)),
        }
    # one row per member: its REPEATS x settings episodes
    members = returns.transpose(0, 3, 1, 2).reshape(2 * returns.shape[0], -1)
    out["within_member_std"] = float(members.std(axis=1, ddof=1).mean())
    out["between_member_std"] = float(members.mean(axis=1).std(ddof=1))
    out["return_mean"] = float(returns.mean())
    return out


def measure(run_dir: Path, npz: Path | None, pairs: int, seed: int, workers: int) -> dict[str, Any]:
    from es_atari.atari.games import resolve_game
    from es_atari.atari.replica import Replica, ReplicaSpec, make_policy
    from es_atari.core.backends import make_backend
    from es_atari.core.config import PlayConfig, load_run_config

    if not (run_dir / runlog.CONFIG_DIR / "config.yaml").exists():
        raise PairNoiseError(f"{run_dir} is not a run directory (no .hydra/config.yaml)")
    if npz is None:
        latest = checkpoint.latest_valid(run_dir)
        if latest is None:
            raise PairNoiseError(f"{run_dir} has no valid checkpoint; pass --checkpoint")
        npz = Path(latest["npz_path"])
    if not npz.exists():
        raise PairNoiseError(f"checkpoint {npz} does not exist")
    if pairs < 3:
        raise PairNoiseError(f"--pairs {pairs} is too few; valid: an integer >= 3")
    config = load_run_config(run_dir)
    game = resolve_game(config.game)
    noop_max, step_cap = config.env.noop_max, config.es.episode_cap.initial
    dim = make_policy(config, game.n_actions).num_params
    generation = checkpoint.load_replica_state(npz)[0].generation
    rng = np.random.default_rng(seed)
    indices = rng.integers(0, config.es.noise.size - dim + 1, size=pairs)
    jobs = jobs_for(indices, rng, noop_max, step_cap, generation)
    spec = ReplicaSpec(PlayConfig.of(config), game.ale_id, str(run_dir), str(npz))
    start = time.perf_counter()
    backend = make_backend(
        "serial" if workers == 1 else "pool", functools.partial(Replica, spec), workers
    )
    try:
        results = backend.map(jobs)
    finally:
        backend.close()
    returns = np.array([r.episode.episode_return for r in results], dtype=np.float64)
    returns = returns.reshape(pairs, REPEATS, len(SETTINGS), 2)
    return {
        "run_dir": str(run_dir),
        "checkpoint": str(npz),
        "game": game.name,
        "pairs": pairs,
        "seed": seed,
        "step_cap": step_cap,
        "frames": int(sum(r.episode.frames for r in results)),
        "wall_s": round(time.perf_counter() - start, 1),
        "figures": summarise(returns),
        "returns_layout": "[pair][repeat][shared, independent][+, -]",
        "returns": returns.tolist(),
        "noise_indices": indices.tolist(),
    }


def main(argv: list[str] | None = None) -> int:
    from es_atari.core.config import default_workers

    parser = argparse.ArgumentParser(prog="python -m experiments.pair_noise", description=__doc__)
    parser.add_argument("run_dir", type=Path)
    parser.add_argument("--checkpoint", type=Path, default=None)
    parser.add_argument("--pairs", type=int, default=20)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=default_workers())
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    out = args.out or args.run_dir / "pair_noise.json"
    try:
        if out.exists():
            raise PairNoiseError(f"{out} exists; nothing was changed. Pass another --out")
        report = measure(args.run_dir, args.checkpoint, args.pairs, args.seed, args.workers)
    except PairNoiseError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    runlog.write_json(out, report)
    fig = report["figures"]
    for setting in SETTINGS:
        print(
            f"{setting:>11}: repeat correlation of d {fig[setting]['repeat_correlation']:.3f}, "
            f"var(d) {fig[setting]['difference_variance']:.2f}"
        )
    print(
        f"returns: mean {fig['return_mean']:.2f}, within-member std {fig['within_member_std']:.2f}"
        f", between-member std {fig['between_member_std']:.2f}; {report['pairs']} pairs, "
        f"{report['frames']:,} frames, {report['wall_s']:.0f} s -> {out}"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
