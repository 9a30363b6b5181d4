"""The training loop: one generation is ask (implicit in the replicas) -> evaluate -> tell -> log.

Everything random is derived from the config's seed through numpy SeedSequences, one stream per
purpose (below), so a run's parameters depend on the config only, never on the number of
workers, on which worker ran which episode, or on where a run was stopped and resumed.

A run directory that already holds a run is resumed, never overwritten: from its newest valid
checkpoint, if its result-changing config is the same (es_atari/checkpoint.py), and a finished
run is not retrained. SIGINT or SIGTERM stop at the end of the current generation with a
checkpoint; a second SIGINT stops at once, keeping the last checkpoint.
"""

from __future__ import annotations

import contextlib
import logging
import os
import platform
import shutil
import signal
import socket
import sys
import time
from collections.abc import Iterator
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from es_atari import checkpoint, runlog, strategy
from es_atari.backends import Backend, make_backend
from es_atari.checkpoint import DriverState
from es_atari.config import default_workers, validate
from es_atari.games import Game
from es_atari.noise import ensure_table
from es_atari.replica import EVAL_MEMBER, ReplicaSpec, Task, make_env, make_policy
from es_atari.rollout import collect_reference_batch

log = logging.getLogger("es_atari")

STREAM_REFERENCE_BATCH = 1  # random play for the VBN batch
STREAM_NOOPS = 2  # per generation: the no-op count of every episode
# (stream 0: noise indices, es_atari/strategy.py; stream 3: evaluation no-ops, evaluate.py)

PACKAGES = (
    "es-atari",
    "numpy",
    "torch",
    "numba",
    "gymnasium",
    "ale-py",
    "hydra-core",
    "opencv-python-headless",
)


class ReplicaDivergenceError(RuntimeError):
    """Replicas disagree on theta after an update: Algorithm 2's premise is broken."""


class Interrupted(Exception):
    """Training stopped by a signal after writing a checkpoint."""

    def __init__(self, signum: int, message: str) -> None:
        super().__init__(message)
        self.signum = signum


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for name in PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def generation_tasks(config: dict[str, Any], generation: int, step_cap: int) -> list[Task]:
    es, noop_max = config["es"], config["env"]["noop_max"]
    rng = np.random.default_rng([config["seed"], STREAM_NOOPS, generation])
    count = es["population"] + es["eval_episodes"]
    noops = rng.integers(1, noop_max + 1, size=count) if noop_max > 0 else np.zeros(count, int)
    member_noops = noops[: es["population"]]
    if es["pair_starts"] == "shared":  # both members of pair i start from member 2i's draw
        member_noops = np.repeat(member_noops[::2], 2)
    tasks = [Task(generation, m, int(n), step_cap) for m, n in enumerate(member_noops)]
    tasks += [
        Task(generation, EVAL_MEMBER, int(noops[es["population"] + k]), step_cap, slot=k)
        for k in range(es["eval_episodes"])
    ]
    return tasks


# -- the run directory: new, or resumed ---------------------------------------------------------


def _check_writable(run_dir: Path, config: dict[str, Any], n_params: int) -> None:
    """Refuse, before any training, a directory that cannot hold this run's checkpoints."""
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        probe = run_dir / ".write-test"
        probe.write_bytes(b"x")
        probe.unlink()
    except OSError as e:
        raise runlog.RunDirError(f"run directory {run_dir} is not writable: {e.strerror}") from None
    env = config["env"]
    batch = config["policy"]["reference_batch_size"] * env["frame_stack"] * env["screen_size"] ** 2
    per_checkpoint = 3 * 4 * n_params + batch
    needed = (config["checkpoint"]["keep"] + 1) * per_checkpoint + 4 * n_params + (64 << 20)
    free = shutil.disk_usage(run_dir).free
    if free < needed:
        raise runlog.RunDirError(
            f"run directory {run_dir} has {free / 2**20:,.0f} MB free; its checkpoints need "
            f"{needed / 2**20:,.0f} MB (checkpoint.keep={config['checkpoint']['keep']})"
        )


def _resume_point(run_dir: Path, config: dict[str, Any]) -> dict[str, Any] | None:
    """For an existing run: refuse a changed config; return its newest valid checkpoint."""
    saved_path = run_dir / runlog.CONFIG_DIR / "config.yaml"
    if not saved_path.exists():
        raise runlog.RunDirError(
            f"run directory {run_dir} holds files but no .hydra/config.yaml; nothing was "
            "changed. Choose another hydra.run.dir"
        )
    saved = OmegaConf.to_container(OmegaConf.load(saved_path), resolve=False)
    differences = checkpoint.config_differences(saved, config)  # type: ignore[arg-type]
    if differences and not config["resume"]["allow_config_change"]:
        raise runlog.RunDirError(
            f"run directory {run_dir} holds a run with a different config; nothing was changed. "
            f"Differing keys: {'; '.join(differences)}. Pass resume.allow_config_change=true "
            "to continue it anyway, or choose another hydra.run.dir"
        )
    if differences:
        log.warning("resuming with a changed config: %s", "; ".join(differences))
    return checkpoint.latest_valid(run_dir)


def train(cfg: DictConfig, run_dir: Path, hydra_files: dict[str, str] | None = None) -> Path:
    """Train (or resume) one game as configured in `run_dir`. Returns `run_dir`."""
    typed = OmegaConf.to_object(cfg)
    game = validate(typed)  # ConfigError before anything is written
    config: dict[str, Any] = OmegaConf.to_container(cfg, resolve=True)  # type: ignore[assignment]
    workers = (
        1
        if config["backend"]["name"] == "serial"
        else (config["backend"]["workers"] or default_workers())
    )
    hydra_files = hydra_files or {"config.yaml": OmegaConf.to_yaml(cfg, resolve=True)}
    n_params = make_policy(config, game.n_actions).num_params
    with runlog.exclusive(run_dir):
        opened = _open_run_dir(config, run_dir, hydra_files, n_params)
        if opened is None:  # finished under this budget: nothing to train
            _evaluate_if_missing(run_dir, config)
            return run_dir
        status, resume = opened
        with _outcome_recorded(run_dir, status), _signals() as stop:
            _train(config, game, workers, run_dir, status, resume, stop)
        if config["evaluate"]["at_end"]:
            _evaluate(run_dir)
    return run_dir


def _open_run_dir(
    config: dict[str, Any], run_dir: Path, hydra_files: dict[str, str], n_params: int
) -> tuple[dict[str, Any], dict[str, Any] | None] | None:
    """Start a new run in `run_dir`, or prepare to resume the one it holds: the status to train
    under and the resume point (None: from scratch). None if the run is already finished."""
    resume = None
    if runlog.is_run_dir(run_dir):
        resume = _resume_point(run_dir, config)
        status_path = run_dir / runlog.STATUS_FILE
        status = runlog.read_json(status_path) if status_path.exists() else {}
        status.setdefault("started", time.time())
        if status.get("state") == "finished" and _budget_met(status, config["budget"]):
            log.info("%s: already finished at %s frames; not retrained", run_dir, status["frames"])
            return None
        logged = _logged_generations(run_dir)
        if resume is None and logged:
            # Training from scratch would rewrite progress.csv from generation 0. This is a run
            # copied without its checkpoints (they are never committed) or with all of them
            # damaged: its log is all that is left of it.
            raise runlog.RunDirError(
                f"run directory {run_dir} has {logged} logged generations but no valid "
                f"checkpoint in {run_dir / checkpoint.CHECKPOINT_DIR}; nothing was changed. "
                "Restore its checkpoints to continue it, or choose another hydra.run.dir"
            )
        _check_writable(run_dir, config, n_params)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        runlog.write_text(
            run_dir / runlog.CONFIG_DIR / f"resumed-{stamp}.yaml", hydra_files["config.yaml"]
        )
        at = resume["generation"] if resume else 0
        log.info("resuming %s from generation %d", run_dir, at)
        status.update(state="running", resumed=status.get("resumed", 0) + 1)
    else:
        _check_writable(run_dir, config, n_params)
        for name, text in hydra_files.items():
            runlog.write_text(run_dir / runlog.CONFIG_DIR / name, text)
        status = {"state": "running", "generation": -1, "frames": 0, "started": time.time()}
    runlog.write_json(run_dir / runlog.STATUS_FILE, status)
    return status, resume


@contextlib.contextmanager
def _outcome_recorded(run_dir: Path, status: dict[str, Any]) -> Iterator[None]:
    """Record in status.json how training ended, if it ended by an exception, so that a reader
    of the run directory (the analysis, a sweep) never sees a dead run as "running"."""
    try:
        yield
    except Interrupted as e:
        status.update(state="interrupted", updated=time.time())
        runlog.write_json(run_dir / runlog.STATUS_FILE, status)
        log.warning("%s", e)
        raise
    except BaseException as e:
        state = "interrupted" if isinstance(e, KeyboardInterrupt) else "failed"
        status.update(state=state, updated=time.time())
        status["error"] = f"{type(e).__name__}: {e}".splitlines()[0]
        runlog.write_json(run_dir / runlog.STATUS_FILE, status)
        raise


def _logged_generations(run_dir: Path) -> int:
    path = run_dir / runlog.PROGRESS_FILE
    if not path.exists():
        return 0
    with path.open() as f:
        return max(sum(1 for _ in f) - 1, 0)  # less the header


def _budget_met(status: dict[str, Any], budget: dict[str, Any]) -> bool:
    """Whether a run at `status` has nothing left to do under `budget` (a larger budget
    extends a finished run from its last checkpoint)."""
    done = status.get("generation", -1) + 1
    return status.get("frames", 0) >= budget["frames"] or (
        budget["generations"] is not None and done >= budget["generations"]
    )


def _evaluate(run_dir: Path) -> None:
    from es_atari.evaluate import evaluate_run

    report = evaluate_run(run_dir)
    log.info(
        "evaluation: %.1f +- %.1f over %d episodes (%s frames) -> %s",
        report["mean"],
        report["std"],
        len(report["scores"]),
        f"{report['frames']:,}",
        run_dir / "eval.json",
    )


def _evaluate_if_missing(run_dir: Path, config: dict[str, Any]) -> None:
    if config["evaluate"]["at_end"] and not (run_dir / "eval.json").exists():
        _evaluate(run_dir)


class _signals:
    """SIGINT / SIGTERM: the first asks for a stop at the end of the generation; a second SIGINT
    raises KeyboardInterrupt at once."""

    def __enter__(self) -> dict[str, int]:
        self.stop: dict[str, int] = {}
        self.previous = {}

        def handler(signum, _frame):
            if self.stop and signum == signal.SIGINT:
                raise KeyboardInterrupt
            self.stop["signum"] = signum
            log.warning(
                "%s: stopping after this generation with a checkpoint (Ctrl-C again: stop now)",
                signal.Signals(signum).name,
            )

        for sig in (signal.SIGINT, signal.SIGTERM):
            self.previous[sig] = signal.signal(sig, handler)
        return self.stop

    def __exit__(self, *exc) -> None:
        for sig, old in self.previous.items():
            signal.signal(sig, old)


def _train(
    config: dict[str, Any],
    game: Game,
    workers: int,
    run_dir: Path,
    status: dict[str, Any],
    resume: dict[str, Any] | None,
    stop: dict[str, int],
) -> None:
    es, seed = config["es"], config["seed"]
    noise = es["noise"]
    t0 = time.perf_counter()
    ensure_table(noise["cache_dir"], noise["size"], noise["seed"])
    log.info(
        "noise table: %s values from seed %d (%.1fs)",
        f"{noise['size']:,}",
        noise["seed"],
        time.perf_counter() - t0,
    )

    batch_path = run_dir / runlog.REFERENCE_BATCH_FILE
    if not batch_path.exists():
        env = make_env(config, game.ale_id)
        rng = np.random.default_rng([seed, STREAM_REFERENCE_BATCH])
        pol = config["policy"]
        batch, ref_frames = collect_reference_batch(
            env,
            pol["reference_batch_size"],
            pol["reference_keep_prob"],
            rng,
            config["env"]["noop_max"],
        )
        env.close()
        runlog.save_reference_batch(batch_path, batch)
        runlog.write_json(
            run_dir / runlog.RUN_FILE,
            {
                "game": game.name,
                "ale_id": game.ale_id,
                "n_actions": game.n_actions,
                "n_params": make_policy(config, game.n_actions).num_params,
                "seed": seed,
                "budget": config["budget"]["name"],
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
            "%s (%s): %d actions; VBN batch of %d from %s random-play frames",
            game.name,
            game.ale_id,
            game.n_actions,
            len(batch),
            f"{ref_frames:,}",
        )

    if resume is None:
        driver = DriverState(episode_cap=es["episode_cap"]["initial"])
    else:
        driver = DriverState(**resume["driver"])
    spec = ReplicaSpec(config, game.ale_id, str(run_dir), resume and resume["npz_path"])
    backend = make_backend(config["backend"]["name"], spec, workers)
    try:
        if len(set(backend.initial_sha256)) != 1:
            raise ReplicaDivergenceError(f"replicas start apart: {backend.initial_sha256}")
        log.info(
            "%d replica(s) ready at generation %d, theta sha256 %s",
            workers,
            driver.generation,
            backend.initial_sha256[0][:12],
        )
        _generations(config, backend, run_dir, status, driver, stop)
        backend.save_theta(str(run_dir / runlog.FINAL_THETA_FILE))
    finally:
        backend.close()
    status.update(state="finished", updated=time.time())
    runlog.write_json(run_dir / runlog.STATUS_FILE, status)
    log.info("finished: %s", run_dir)


def _checkpoint(backend: Backend, run_dir: Path, driver: DriverState, config) -> None:
    npz = checkpoint.npz_path(run_dir, driver.generation)
    digest = backend.save_checkpoint(str(npz))
    checkpoint.write_manifest(
        run_dir, driver, digest, config, versions(), config["checkpoint"]["keep"]
    )


def _resume_command(run_dir: Path) -> str:
    try:
        overrides = OmegaConf.load(run_dir / runlog.CONFIG_DIR / "overrides.yaml")
        args = [str(o) for o in overrides if not str(o).startswith("hydra.run.dir=")]
    except (OSError, ValueError):
        args = []
    quoted = " ".join(f"'{a}'" if any(c in a for c in " *'\"") else a for a in args)
    return f"python -m es_atari {quoted} hydra.run.dir={run_dir}".replace("  ", " ")


def _generations(
    config,
    backend: Backend,
    run_dir: Path,
    status: dict[str, Any],
    driver: DriverState,
    stop: dict[str, int],
) -> None:
    """The generation loop: tasks out, scalars back, the update broadcast, one row logged."""
    es, budget = config["es"], config["budget"]
    cap_params = strategy.EpisodeCapParams(**es["episode_cap"])
    progress = runlog.ProgressLog(run_dir / runlog.PROGRESS_FILE)
    progress.load(keep_below=driver.generation)  # rows after the checkpoint are redone
    population = es["population"]
    start = time.perf_counter() - driver.wall_s

    def finished() -> bool:
        if driver.frames >= budget["frames"]:
            return True
        return budget["generations"] is not None and driver.generation >= budget["generations"]

    while not finished():
        generation, cap = driver.generation, driver.episode_cap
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
        infos = backend.tell(generation, returns.reshape(population // 2, 2))
        if len({info.theta_sha256 for info in infos}) != 1:
            shas = sorted({info.theta_sha256 for info in infos})
            raise ReplicaDivergenceError(f"generation {generation}: replicas disagree: {shas}")

        lengths = np.array([r.episode.steps for r in pop])
        driver.frames += sum(r.episode.frames for r in pop)
        driver.steps += int(lengths.sum())
        driver.episodes += population
        driver.eval_frames += sum(r.episode.frames for r in evals)
        driver.wall_s = time.perf_counter() - start
        row = _progress_row(
            driver,
            generation,
            cap,
            pop,
            evals,
            infos[0],
            backend,
            time.perf_counter() - gen_start,
            sum(r.seconds for r in results),
        )
        progress.append(row)
        _log_generation(row)
        driver.generation += 1
        driver.episode_cap = strategy.next_episode_cap(cap, lengths, cap_params)
        status.update(generation=generation, frames=driver.frames, updated=time.time())
        runlog.write_json(run_dir / runlog.STATUS_FILE, status)

        if driver.generation % config["checkpoint"]["every"] == 0 or finished() or stop:
            _checkpoint(backend, run_dir, driver, config)
        if stop:
            raise Interrupted(
                stop["signum"],
                f"stopped by {signal.Signals(stop['signum']).name} after generation {generation} "
                f"(checkpoint written). Continue with: {_resume_command(run_dir)}",
            )


def _progress_row(
    driver: DriverState,
    generation: int,
    cap: int,
    pop,
    evals,
    info,
    backend: Backend,
    gen_s: float,
    busy_s: float,
) -> dict[str, Any]:
    """One progress.csv row (columns: runlog.PROGRESS_COLUMNS)."""
    returns = np.array([r.episode.episode_return for r in pop], dtype=np.float64)
    frames = sum(r.episode.frames for r in pop)
    return {
        "generation": generation,
        "frames": driver.frames,
        "steps": driver.steps,
        "episodes": driver.episodes,
        "wall_s": round(driver.wall_s, 3),
        "generation_s": round(gen_s, 3),
        "frames_per_s": round(frames / gen_s, 1),
        "pop_return_mean": float(returns.mean()),
        "pop_return_median": float(np.median(returns)),
        "pop_return_max": float(returns.max()),
        "pop_return_min": float(returns.min()),
        "pop_return_std": float(returns.std()),
        "pop_length_mean": float(np.mean([r.episode.steps for r in pop])),
        "pop_truncated_frac": float(np.mean([r.episode.truncated for r in pop])),
        "eval_return_mean": (
            float(np.mean([r.episode.episode_return for r in evals])) if evals else None
        ),
        "eval_episodes": len(evals),
        "eval_frames": driver.eval_frames,
        "episode_cap": cap,
        "update_norm": info.update_norm,
        "gradient_norm": info.gradient_norm,
        "theta_norm": info.theta_norm,
        "theta_sha256": info.theta_sha256,
        "workers": backend.workers,
        "busy_frac": round(busy_s / (backend.workers * gen_s), 4),
        "worker_failures": 0,
        "bytes_per_worker": int(np.mean(backend.traffic_bytes())),
    }


def _log_generation(row: dict[str, Any]) -> None:
    evaluation = row["eval_return_mean"]
    log.info(
        "gen %4d | frames %11s | %6.0f fps | pop mean %7.1f max %7.1f | eval %s | cap %d | %.1fs",
        row["generation"],
        f"{row['frames']:,}",
        row["frames_per_s"],
        row["pop_return_mean"],
        row["pop_return_max"],
        "   -  " if evaluation is None else f"{evaluation:7.1f}",
        row["episode_cap"],
        row["generation_s"],
    )
