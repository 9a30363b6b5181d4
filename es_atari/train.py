"""The training loop: one generation is ask (implicit in the replicas) -> evaluate -> tell -> log.

Everything random is derived from the config's seed through numpy SeedSequences, one stream per
purpose (below), so a run's parameters depend on the config only, never on the number of
workers or on which worker ran which episode.
"""

from __future__ import annotations

import logging
import os
import platform
import socket
import sys
import time
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from es_atari import runlog, strategy
from es_atari.backends import make_backend
from es_atari.config import default_workers, validate
from es_atari.games import Game
from es_atari.noise import ensure_table
from es_atari.replica import EVAL_MEMBER, ReplicaSpec, Task, make_env, make_policy
from es_atari.rollout import collect_reference_batch

log = logging.getLogger("es_atari")

STREAM_REFERENCE_BATCH = 1  # random play for the VBN batch
STREAM_NOOPS = 2  # per generation: the no-op count of every episode

PACKAGES = (
    "es-atari",
    "numpy",
    "torch",
    "gymnasium",
    "ale-py",
    "hydra-core",
    "opencv-python-headless",
)


class ReplicaDivergenceError(RuntimeError):
    """Replicas disagree on theta after an update: Algorithm 2's premise is broken."""


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def prepare_run_dir(run_dir: Path, cfg: DictConfig, hydra_files: dict[str, str]) -> None:
    """Refuse a directory that holds a run; check it is writable; write the config files."""
    if runlog.is_run_dir(run_dir):
        raise runlog.RunDirError(
            f"run directory {run_dir} already holds a run; nothing was changed. "
            "Choose another hydra.run.dir"
        )
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        probe = run_dir / ".write-test"
        probe.write_bytes(b"x")
        probe.unlink()
    except OSError as e:
        raise runlog.RunDirError(f"run directory {run_dir} is not writable: {e.strerror}") from None
    for name, text in hydra_files.items():
        runlog.write_text(run_dir / runlog.CONFIG_DIR / name, text)


def generation_tasks(config: dict[str, Any], generation: int, step_cap: int) -> list[Task]:
    es, noop_max = config["es"], config["env"]["noop_max"]
    rng = np.random.default_rng([config["seed"], STREAM_NOOPS, generation])
    count = es["population"] + es["eval_episodes"]
    noops = rng.integers(1, noop_max + 1, size=count) if noop_max > 0 else np.zeros(count, int)
    tasks = [Task(generation, m, int(noops[m]), step_cap) for m in range(es["population"])]
    tasks += [
        Task(generation, EVAL_MEMBER, int(noops[es["population"] + k]), step_cap, slot=k)
        for k in range(es["eval_episodes"])
    ]
    return tasks


def train(cfg: DictConfig, run_dir: Path, hydra_files: dict[str, str] | None = None) -> Path:
    """Train one game as configured, writing everything into `run_dir`. Returns `run_dir`."""
    typed = OmegaConf.to_object(cfg)
    game = validate(typed)  # ConfigError before anything is written
    config: dict[str, Any] = OmegaConf.to_container(cfg, resolve=True)  # type: ignore[assignment]
    workers = (
        1
        if config["backend"]["name"] == "serial"
        else (config["backend"]["workers"] or default_workers())
    )
    hydra_files = hydra_files or {"config.yaml": OmegaConf.to_yaml(cfg, resolve=True)}
    prepare_run_dir(run_dir, cfg, hydra_files)

    started = time.time()
    status = {"state": "running", "generation": -1, "frames": 0, "started": started}
    runlog.write_json(run_dir / runlog.STATUS_FILE, status)
    try:
        _train(config, game, workers, run_dir, status)
    except BaseException as e:
        status.update(state="failed", error=f"{type(e).__name__}: {e}".splitlines()[0])
        status["updated"] = time.time()
        runlog.write_json(run_dir / runlog.STATUS_FILE, status)
        raise
    return run_dir


def _train(
    config: dict[str, Any], game: Game, workers: int, run_dir: Path, status: dict[str, Any]
) -> None:
    es, budget, seed = config["es"], config["budget"], config["seed"]
    noise = es["noise"]
    t0 = time.perf_counter()
    ensure_table(noise["cache_dir"], noise["size"], noise["seed"])
    log.info(
        "noise table: %s values from seed %d (%.1fs)",
        f"{noise['size']:,}",
        noise["seed"],
        time.perf_counter() - t0,
    )

    env = make_env(config, game.ale_id)
    policy = make_policy(config, env.n_actions)
    rng = np.random.default_rng([seed, STREAM_REFERENCE_BATCH])
    pol = config["policy"]
    batch, ref_frames = collect_reference_batch(
        env, pol["reference_batch_size"], pol["reference_keep_prob"], rng, config["env"]["noop_max"]
    )
    env.close()
    runlog.save_reference_batch(run_dir / runlog.REFERENCE_BATCH_FILE, batch)
    runlog.write_json(
        run_dir / runlog.RUN_FILE,
        {
            "game": game.name,
            "ale_id": game.ale_id,
            "n_actions": game.n_actions,
            "n_params": policy.num_params,
            "seed": seed,
            "budget": budget["name"],
            "backend": config["backend"]["name"],
            "workers": workers,
            "reference_batch_frames": ref_frames,
            "versions": versions(),
            "host": socket.gethostname(),
            "cpus": os.cpu_count(),
            "command": sys.argv,
            "started": status["started"],
        },
    )
    log.info(
        "%s (%s): %s parameters, %d actions; VBN batch of %d from %s random-play frames",
        game.name,
        game.ale_id,
        f"{policy.num_params:,}",
        game.n_actions,
        len(batch),
        f"{ref_frames:,}",
    )

    spec = ReplicaSpec(config, game.ale_id, str(run_dir))
    backend = make_backend(config["backend"]["name"], spec, workers)
    try:
        if len(set(backend.initial_sha256)) != 1:
            raise ReplicaDivergenceError(f"replicas start apart: {backend.initial_sha256}")
        log.info("%d replica(s) ready, theta sha256 %s", workers, backend.initial_sha256[0][:12])
        _generations(config, backend, run_dir, status)
        backend.save_theta(str(run_dir / runlog.FINAL_THETA_FILE))
    finally:
        backend.close()
    status.update(state="finished", updated=time.time())
    runlog.write_json(run_dir / runlog.STATUS_FILE, status)
    log.info("finished: %s", run_dir)


def _generations(config, backend, run_dir: Path, status: dict[str, Any]) -> None:
    es, budget = config["es"], config["budget"]
    cap_cfg = es["episode_cap"]
    cap_params = strategy.EpisodeCapParams(
        cap_cfg["mode"],
        cap_cfg["initial"],
        cap_cfg["ratio"],
        cap_cfg["minimum"],
        cap_cfg["maximum"],
    )
    progress = runlog.ProgressLog(run_dir / runlog.PROGRESS_FILE)
    population, pairs = es["population"], es["population"] // 2
    cap = cap_params.initial
    frames = steps = episodes = eval_frames = 0
    start = time.perf_counter()
    generation = 0
    while True:
        gen_start = time.perf_counter()
        results = backend.evaluate(generation_tasks(config, generation, cap))
        pop = sorted(
            (r for r in results if r.task.member != EVAL_MEMBER), key=lambda r: r.task.member
        )
        evals = sorted(
            (r for r in results if r.task.member == EVAL_MEMBER), key=lambda r: r.task.slot
        )
        if [r.task.member for r in pop] != list(range(population)):
            raise RuntimeError(f"generation {generation}: results do not cover the population")
        returns = np.array([r.episode.episode_return for r in pop], dtype=np.float64)
        lengths = np.array([r.episode.steps for r in pop])
        infos = backend.tell(generation, returns.reshape(pairs, 2))
        shas = {info.theta_sha256 for info in infos}
        if len(shas) != 1:
            raise ReplicaDivergenceError(f"generation {generation}: replicas disagree: {shas}")
        info = infos[0]
        gen_frames = sum(r.episode.frames for r in pop)
        frames += gen_frames
        steps += int(lengths.sum())
        episodes += population
        eval_frames += sum(r.episode.frames for r in evals)
        gen_s = time.perf_counter() - gen_start
        traffic = backend.traffic_bytes()
        eval_mean = float(np.mean([r.episode.episode_return for r in evals])) if evals else None
        row = {
            "generation": generation,
            "frames": frames,
            "steps": steps,
            "episodes": episodes,
            "wall_s": round(time.perf_counter() - start, 3),
            "generation_s": round(gen_s, 3),
            "frames_per_s": round(gen_frames / gen_s, 1),
            "pop_return_mean": float(returns.mean()),
            "pop_return_median": float(np.median(returns)),
            "pop_return_max": float(returns.max()),
            "pop_return_min": float(returns.min()),
            "pop_return_std": float(returns.std()),
            "pop_length_mean": float(lengths.mean()),
            "pop_truncated_frac": float(np.mean([r.episode.truncated for r in pop])),
            "eval_return_mean": eval_mean,
            "eval_episodes": len(evals),
            "eval_frames": eval_frames,
            "episode_cap": cap,
            "update_norm": info.update_norm,
            "gradient_norm": info.gradient_norm,
            "theta_norm": info.theta_norm,
            "theta_sha256": info.theta_sha256,
            "workers": backend.workers,
            "busy_frac": round(sum(r.seconds for r in results) / (backend.workers * gen_s), 4),
            "worker_failures": 0,
            "bytes_per_worker": int(np.mean(traffic)),
        }
        progress.append(row)
        status.update(generation=generation, frames=frames, updated=time.time())
        runlog.write_json(run_dir / runlog.STATUS_FILE, status)
        log.info(
            "gen %4d | frames %11s | %6.0f fps | pop mean %7.1f max %7.1f | eval %s | cap %d | %.1fs",  # noqa: E501
            generation,
            f"{frames:,}",
            row["frames_per_s"],
            row["pop_return_mean"],
            row["pop_return_max"],
            "   -  " if eval_mean is None else f"{eval_mean:7.1f}",
            cap,
            gen_s,
        )
        cap = strategy.next_episode_cap(cap, lengths, cap_params)
        generation += 1
        if frames >= budget["frames"]:
            break
        if budget["generations"] is not None and generation >= budget["generations"]:
            break
