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
  update cost    one ES update at the paper's population (5,000 episodes, the full network, the
                 250M noise table), against the wall time of a generation at that population
                 estimated from the measured frames per episode and training throughput;
  memory         peak total RSS and PSS of the training process tree, and the noise table's
                 mapping in each worker: resident in each, but counted once in PSS (one copy).

Where the time goes is printed as an accounting of the N-worker run (emulation, policy steps,
VBN per episode, the rest), from the costs measured above.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import platform
import re
import sys
import tempfile
import threading
import time
from pathlib import Path

for _name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_name, "1")

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import psutil  # noqa: E402


def _ceiling_worker(args) -> tuple[int, float]:
    ale_id, seconds, seed = args
    import cv2

    from es_atari.atari import AtariEnv, Preprocessing

    cv2.setNumThreads(1)
    env = AtariEnv(ale_id, Preprocessing(), seed=seed)
    rng = np.random.default_rng(seed)
    env.reset(int(rng.integers(1, 31)))
    frames, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        for _ in range(100):
            _, _, done = env.step(int(rng.integers(env.n_actions)))
            if done:
                frames += env.episode_frames
                env.reset(int(rng.integers(1, 31)))
    elapsed = time.perf_counter() - start
    return frames + env.episode_frames, elapsed


def measure_ceiling(ale_id: str, processes: int, seconds: float) -> dict[str, float]:
    with mp.get_context("spawn").Pool(processes) as pool:
        one = pool.map(_ceiling_worker, [(ale_id, seconds, 0)])[0]
        many = pool.map(_ceiling_worker, [(ale_id, seconds, i) for i in range(processes)])
    return {
        "frames_per_s_1": one[0] / one[1],
        f"frames_per_s_{processes}": sum(f / t for f, t in many),
    }


def measure_policy(ale_id: str, steps: int) -> dict[str, float]:
    import torch

    from es_atari.atari import AtariEnv, Preprocessing
    from es_atari.policy import AtariPolicy
    from es_atari.rollout import collect_reference_batch

    torch.set_num_threads(1)
    env = AtariEnv(ale_id, Preprocessing())
    batch, _ = collect_reference_batch(env, 128, 0.05, np.random.default_rng(0), 30)
    policy = AtariPolicy(env.n_actions)
    policy.set_reference_batch(batch)
    rng = np.random.default_rng(0)
    theta = policy.init_theta(0) + 0.02 * rng.standard_normal(policy.num_params).astype(np.float32)
    frozen = policy.freeze(theta)  # compiles (or loads) the numba kernels
    obs, trajectory = env.reset(3), []
    while len(trajectory) < steps:
        obs, _, done = env.step(frozen.act(obs))  # the policy's own play, as in training
        trajectory.append(obs.copy())
        if done:
            obs = env.reset(3)
    out: dict[str, float] = {}
    for name, forward in (("numba_us", "numba"), ("torch_folded_us", "torch")):
        frozen = policy.freeze(theta, forward)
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
        policy.freeze(theta)
    out["freeze_ms"] = (time.perf_counter() - start) / 10 * 1e3
    out["n_params"] = policy.num_params
    return out


class TreeSampler(threading.Thread):
    """Samples RSS and PSS of this process and its children; keeps the peaks.

    Reading a process's smaps walks its page tables (milliseconds with the noise table mapped),
    so memory is sampled every 2 s and the noise mapping every 10 s: about 0.5% of a core, not
    enough to disturb the throughput being measured.
    """

    def __init__(self, noise_file: str, interval: float = 2.0, map_every: int = 5) -> None:
        super().__init__(daemon=True)
        self.noise_file, self.interval, self.map_every = noise_file, interval, map_every
        self.peak_rss = self.peak_pss = 0
        self.noise_maps: list[dict[str, int]] = []
        self._halt = threading.Event()

    def run(self) -> None:
        tick = 0
        while not self._halt.wait(self.interval):
            procs = [psutil.Process(), *psutil.Process().children(recursive=True)]
            rss = pss = 0
            maps = []
            for p in procs:
                try:
                    info = p.memory_full_info()
                    rss += info.rss
                    pss += info.pss
                    if tick % self.map_every == 0:
                        m = _mapping(p.pid, self.noise_file)
                        if m:
                            maps.append(m)
                except (psutil.NoSuchProcess, psutil.AccessDenied):
                    continue
            tick += 1
            self.peak_rss, self.peak_pss = max(self.peak_rss, rss), max(self.peak_pss, pss)
            if sum(m["rss"] for m in maps) > sum(m["rss"] for m in self.noise_maps):
                self.noise_maps = maps

    def stop(self) -> None:
        self._halt.set()
        self.join()


_MAPPING_HEADER = re.compile(r"^[0-9a-f]+-[0-9a-f]+ ")


def _mapping(pid: int, path: str) -> dict[str, int] | None:
    """Resident and proportional size of `path`'s mapping in process `pid` (/proc smaps)."""
    try:
        lines = Path(f"/proc/{pid}/smaps").read_text().splitlines()
    except OSError:
        return None
    found, out = False, {"pid": pid, "rss": 0, "pss": 0}
    for line in lines:
        if _MAPPING_HEADER.match(line):  # "start-end perms offset dev inode path"
            found = line.rstrip().endswith(path)
        elif found and line.startswith("Rss:"):
            out["rss"] += int(line.split()[1]) * 1024
        elif found and line.startswith("Pss:"):
            out["pss"] += int(line.split()[1]) * 1024
    return out if out["rss"] else None


def measure_training(
    game: str,
    seed: int,
    workers: int,
    generations: int,
    population: int,
    run_root: Path,
    noise_file: str,
) -> dict[str, float]:
    from hydra import compose, initialize_config_dir

    import es_atari.__main__  # noqa: F401  (registers the config schema and resolvers)
    from es_atari.train import train

    conf = Path(__file__).resolve().parents[1] / "conf"
    overrides = [
        f"game={game}",
        f"seed={seed}",
        "budget=local",
        "backend=pool",
        f"backend.workers={workers}",
        f"budget.generations={generations}",
        f"es.population={population}",
    ]
    with initialize_config_dir(version_base="1.3", config_dir=str(conf)):
        cfg = compose(config_name="config", overrides=overrides)
    sampler = TreeSampler(noise_file)
    sampler.start()
    run_dir = train(cfg, run_root / f"workers{workers}")
    sampler.stop()
    df = pd.read_csv(run_dir / "progress.csv")
    steady = df.iloc[1:]  # generation 0 includes compiling the kernels on a cold cache
    frames = df["frames"].diff().fillna(df["frames"]).iloc[steady.index]
    steps = df["steps"].diff().fillna(df["steps"]).iloc[steady.index]
    seconds = steady["generation_s"].sum()
    return {
        "frames_per_s": float(frames.sum() / seconds),
        "frames_per_s_by_generation": [float(x) for x in steady["frames_per_s"]],
        "generations_measured": len(steady),
        "frames_measured": int(frames.sum()),
        "steps_measured": int(steps.sum()),
        "episodes_measured": int(population * len(steady)),
        "seconds_measured": float(seconds),
        "frames_per_episode": float(frames.sum() / (population * len(steady))),
        "busy_frac": float(steady["busy_frac"].mean()),
        "bytes_per_worker": float(steady["bytes_per_worker"].mean()),
        "peak_rss_bytes": sampler.peak_rss,
        "peak_pss_bytes": sampler.peak_pss,
        "noise_mappings": sampler.noise_maps,
        "theta_sha256_last": str(df["theta_sha256"].iloc[-1]),
    }


def measure_update(cache_dir: str, n_params: int, population: int, reps: int) -> dict[str, float]:
    from es_atari import strategy
    from es_atari.noise import NoiseTable

    table = NoiseTable.open(cache_dir, 250_000_000, 123)
    params = strategy.ESParams(population, 0.02, 0.01, 0.9, 0.999, 1e-8, 0.005, "average", 0)
    rng = np.random.default_rng(0)
    state = strategy.init_state(rng.standard_normal(n_params).astype(np.float32) * 0.05)
    returns = rng.normal(-20, 1, size=(population // 2, 2)).round()
    times = []
    for _ in range(reps):
        indices = strategy.ask(state, params, table.size, n_params)
        start = time.perf_counter()
        state, _ = strategy.tell(state, params, table, indices, returns)
        times.append(time.perf_counter() - start)
    return {"update_s": float(np.median(times)), "update_s_all": times}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--game", default="Pong")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=None, help="default: one per core")
    parser.add_argument(
        "--generations", type=int, default=6, help="training generations per run (first skipped)"
    )
    parser.add_argument("--population", type=int, default=60)
    parser.add_argument("--ceiling-seconds", type=float, default=10.0)
    parser.add_argument("--policy-steps", type=int, default=2000)
    parser.add_argument("--out", default=None, help="JSON path (default: runs/bench/<game>.json)")
    args = parser.parse_args(argv)

    from es_atari.config import default_workers
    from es_atari.games import UnknownGameError, resolve_game
    from es_atari.noise import ensure_table

    try:
        game = resolve_game(args.game)
    except UnknownGameError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    workers = args.workers or default_workers()
    if workers < 1 or args.generations < 2 or args.population < 2 or args.population % 2:
        print(
            "error: --workers >= 1, --generations >= 2 and an even --population >= 2 are required",
            file=sys.stderr,
        )
        return 2
    out_path = Path(args.out or f"runs/bench/{game.slug}.json")
    cache = os.environ.get("ES_ATARI_CACHE", str(Path("~/.cache/es_atari").expanduser()))
    noise_file = str(ensure_table(cache, 250_000_000, 123))

    def say(msg: str) -> None:
        print(f"[bench] {msg}", flush=True)

    say(f"{game.name}, seed {args.seed}, {workers} process(es); ceiling ...")
    ceiling = measure_ceiling(game.ale_id, workers, args.ceiling_seconds)
    say("policy cost ...")
    policy = measure_policy(game.ale_id, args.policy_steps)
    training = {}
    with tempfile.TemporaryDirectory(prefix="es-bench-") as tmp:
        for n in sorted({1, workers}):
            say(
                f"training with {n} worker(s), {args.generations} generations of "
                f"{args.population} ..."
            )
            training[n] = measure_training(
                game.name, args.seed, n, args.generations, args.population, Path(tmp), noise_file
            )
    say("update at the paper's population ...")
    update = measure_update(cache, policy["n_params"], 5000, reps=3)

    t1, tn = training[1], training[workers]
    c1, cn = ceiling["frames_per_s_1"], ceiling[f"frames_per_s_{workers}"]
    episode_frames = tn["frames_per_episode"]
    paper_generation_s = 5000 * episode_frames / tn["frames_per_s"] + update["update_s"]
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
        "seed": args.seed,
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
            "per_core_over_paper": tn["frames_per_s"] / workers / 390.0,
        },
        "update": {
            **update,
            "paper_generation_s_estimate": paper_generation_s,
            "fraction_of_generation": update["update_s"] / paper_generation_s,
        },
        "accounting_of_worker_time": accounting,
        "steps_per_episode": steps_per_episode,
        "noise_table_file": noise_file,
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
        ("per core / paper's 390 frames/s/CPU", f"{result['ratios']['per_core_over_paper']:.1f}x"),
        ("worker busy fraction", f"{tn['busy_frac']:.3f}"),
        ("ES update, 5,000 episodes (s)", f"{update['update_s']:.2f}"),
        ("  / generation at 5,000 episodes", f"{result['update']['fraction_of_generation']:.4f}"),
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
