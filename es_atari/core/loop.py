"""The training loop: the driver's side of the paper's Algorithm 2 (Salimans et al. 2017, §2.1).

Each generation, in `run_generations`:

    ask       this generation's noise indices, a function of seed and generation (strategy.ask)
    evaluate  tasks out (member, noise index, no-ops), one scalar result back per task
    tell      the returns broadcast; each machine's workers compute the gradient once between
              them, and every replica applies the same update to its own theta
    log       one progress.csv row; a checkpoint when due

The driver holds no theta: the replicas own it, and after start-up only tasks and scalars cross
a process boundary. Everything random comes from es_atari/core/streams.py, so a run's parameters
depend on its config only, never on the number of workers or on where it was stopped and
resumed. The run directory's lifecycle (new, resumed, refused, status, signals) is
es_atari/core/rundir.py.

The loop knows no environment: what differs between kinds, the replicas and the evaluate step
among it, is the config's `Kind` (es_atari/core/kinds.py; Atari's is es_atari/atari/kind.py,
MuJoCo's es_atari/mujoco/kind.py), chosen by its env group.
"""

from __future__ import annotations

import functools
import logging
import math
import signal
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from es_atari.core import (
    checkpoint,
    kinds,
    lock,
    rundir,
    runlog,
    shared_gradient,
    signals,
    strategy,
    tensorboard,
)
from es_atari.core.backends import (
    Backend,
    CapacityError,
    StoppedAtStart,
    WorkerError,
    make_backend,
)
from es_atari.core.backends.recovery import Deadline
from es_atari.core.batches import BATCHES_FILE, BatchLog
from es_atari.core.checkpoint import DriverState
from es_atari.core.config import Config, default_workers, es_params, to_config
from es_atari.core.generation import Ask, Generation, NonFiniteError
from es_atari.core.kinds import Kind
from es_atari.core.noise import NoiseTableError, verify_table
from es_atari.core.progress import Budget, budget_line
from es_atari.core.rundir import Interrupted, RunDir, TrainingStopped
from es_atari.core.validation import validate

log = logging.getLogger("es_atari")


class ReplicaDivergenceError(RuntimeError):
    """Replicas disagree on theta after an update: Algorithm 2's premise is broken."""


def train(
    cfg: Config | DictConfig, run_dir: Path, hydra_files: dict[str, str] | None = None
) -> Path:
    """Train (or resume) one game as configured, in `run_dir`; evaluate it. Returns `run_dir`.
    The command line hands a typed Config, parsed once; a composed DictConfig (tests, tools)
    is parsed here."""
    config = cfg if isinstance(cfg, Config) else to_config(cfg)
    game = validate(config)  # ConfigError before anything is written
    kind = kinds.of(config)
    n_params = kind.num_params(config, game)
    hydra_files = hydra_files or {"config.yaml": OmegaConf.to_yaml(cfg, resolve=True)}
    with lock.exclusive(run_dir):
        run = rundir.open_run(run_dir, config, hydra_files, n_params)
        if run is not None:
            with run.outcome_recorded(), signals.stop_signals() as stop:
                _train(config, kind, game, n_params, run, stop)
        if config.evaluate.at_end and (run or not (run_dir / runlog.EVAL_FILE).exists()):
            _evaluate(run_dir)
    return run_dir


def _train(
    config: Config, kind: Kind, game: Any, n_params: int, run: RunDir, stop: dict[str, int]
) -> None:
    noise, be = config.es.noise, config.backend
    started = time.perf_counter()
    try:  # built once per machine; checked against its checksum at every start
        checksum = verify_table(noise.cache_dir, noise.size, noise.seed)
    except NoiseTableError as e:
        raise TrainingStopped(str(e)) from e
    seconds = time.perf_counter() - started
    log.info("noise table: %s values from seed %d (%.1fs)", f"{noise.size:,}", noise.seed, seconds)
    workers = {"serial": 1, "ray": be.actors}.get(be.name, be.workers or default_workers())
    kind.prepare(config, game, run, n_params, workers)

    driver = DriverState.from_saved(run.resume["driver"]) if run.resume else DriverState()
    if not run.resume:
        driver.episode_cap = config.es.episode_cap.initial
    start = checkpoint.ReplicaStart.of(run.resume) if run.resume else None
    factory = kind.replica_factory(config, game, run.path, start)
    # A replacement for a worker that dies starts from the newest checkpoint, as a resume does
    # (es_atari/core/backends/recovery.py); a Ray node finds or builds the table, checked as here.
    restart = functools.partial(
        checkpoint.restart_point, functools.partial(kind.replica_factory, config, game, run.path)
    )
    node_setup = functools.partial(verify_table, noise.cache_dir, noise.size, noise.seed, checksum)
    try:
        backend = make_backend(
            be.name,
            factory,
            workers,
            max_failures=be.max_failures_per_generation,
            restart=restart,
            node_setup=node_setup,
            address=be.address,
            cpus_per_worker=be.cpus_per_actor,
            replicas_per_actor=be.replicas_per_actor,
            connect_timeout_s=be.connect_timeout_s,
            placement=be.placement,
            deadline=Deadline(
                be.deadline_s, be.deadline_factor, be.deadline_min_s, be.deadline_first_s
            ),
        )
        try:
            shas = backend.broadcast("theta_sha256")
            if len(set(shas)) != 1:
                raise ReplicaDivergenceError(f"replicas start apart: {shas}")
            log.info(
                "%d replica(s) at generation %d, theta %s",
                backend.workers,
                driver.generation,
                shas[0][:12],
            )
            run_generations(config, n_params, backend, run, driver, stop, kind)
            backend.call("save_theta", str(run.path / runlog.FINAL_THETA_FILE))
            kind.finish(run, driver.kind_state, config)
        finally:
            backend.close()
    except StoppedAtStart as e:  # Ctrl-C or SIGTERM while joining a cluster: at once
        raise Interrupted(e.signum, e.what, run.resume_command()) from None
    except CapacityError as e:  # the same command would be refused again: no "Continue with"
        raise TrainingStopped(str(e)) from e
    except (WorkerError, NonFiniteError) as e:
        where = " (its traceback: status.json)" if getattr(e, "details", "") else ""
        raise TrainingStopped(f"{e}{where}; {run.last_checkpoint_note()}") from e
    run.set_status(state="finished")
    log.info("finished: %s", run.path)


def run_generations(
    config: Config,
    n_params: int,
    backend: Backend,
    run: RunDir,
    driver: DriverState,
    stop: dict[str, int],
    kind: Kind,
) -> None:
    """Algorithm 2 from the driver's side, one generation per pass, until the budget is met;
    the kind plays the evaluate step and says what its state adds to the tell."""
    params, noise_size = es_params(config), config.es.noise.size
    cap_rule = strategy.EpisodeCapParams(**asdict(config.es.episode_cap))
    progress = runlog.ProgressLog(run.path / runlog.PROGRESS_FILE)
    progress.load(keep_below=driver.generation)  # rows after the checkpoint are redone
    board = tensorboard.board(run.path, driver.frames)  # +logging=tensorboard; else a no-op
    clock = time.perf_counter() - driver.wall_s
    if run.resume is None:
        # The initial state too: a run killed before its first due checkpoint (a preempted
        # job, a machine that stops) is then continued, not refused for its logged rows.
        _checkpoint(backend, run, driver, config)
    budget = Budget.of(config)
    last_eval = _last_eval(progress.rows)  # budget.target_return reads the newest evaluation
    batches = BatchLog(run.path / BATCHES_FILE)  # first_to_finish's pairs: a resume replays them
    batches.load(resumed_at=driver.generation)
    said = shared_gradient.Fallbacks()
    while not budget.met(driver.generation, driver.frames, last_eval):
        generation, cap, started = driver.generation, driver.episode_cap, time.perf_counter()
        indices = strategy.ask(params, generation, noise_size, n_params)  # ask
        replay = batches.replay(generation)
        done = kind.play(config, backend, Ask(generation, indices, cap, driver.kind_state, replay))
        played = time.perf_counter()
        # the batch's pairs: every pair, or a prefix (a MuJoCo batch filled before its last),
        # or those that finished first (first_to_finish; logged before the update)
        used = done.used(indices)
        if done.pair_ids is not None:
            batches.append(generation, done.pair_ids)
        # tell: each machine's workers compute the gradient once between them, then every
        # replica takes the step itself (es_atari/core/shared_gradient.py); one round to each
        # machine where the backend can (Ray's node pools), else the split's and the tell's
        shared = kind.broadcast(config, done.kind_state)  # with the returns: scalars, no theta
        returns = done.returns_by_pair
        split, infos, split_s = backend.split_then_broadcast(
            "share_gradient",
            (generation, used, returns),
            "tell",
            (generation, used, returns, shared),
        )
        fallbacks = said.count(split)  # workers not sharing in memory: said once, counted
        info = _agreed(generation, infos)  # tell: every replica applied the same update
        phases = {  # the driver's wall time in each: where a cluster's overhead goes
            "play_s": round(played - started, 4),
            "split_s": round(split_s, 4),
            "tell_s": round(time.perf_counter() - played - split_s, 4),
        }

        driver.generation += 1  # log
        driver.frames += done.frames
        driver.steps += done.steps
        driver.episodes += len(done.population)
        driver.eval_frames += done.eval_frames
        driver.kind_state = done.kind_state
        driver.wall_s = time.perf_counter() - clock
        driver.episode_cap = strategy.next_episode_cap(cap, done.lengths, cap_rule)
        row = progress_row(driver, done, info, cap, backend, time.perf_counter() - started)
        row["shared_fallbacks"] = fallbacks
        row["cut_episodes"] = done.cut_episodes
        row |= phases
        board.write(row)  # before the log: a kill between the two leaves no logged row unseen
        progress.append(row)
        _log_generation(row, config)
        run.set_status(generation=generation, frames=driver.frames)
        last_eval = row["eval_return_mean"]
        done_all = budget.met(driver.generation, driver.frames, last_eval)
        if driver.generation % config.checkpoint.every == 0 or stop or done_all:
            _checkpoint(backend, run, driver, config)
        if stop:
            name = signal.Signals(stop["signum"]).name
            what = f"stopped by {name} after generation {generation} (checkpoint written)"
            raise Interrupted(stop["signum"], what, run.resume_command())


def _last_eval(rows: list[dict[str, Any]]) -> float | None:
    """The newest logged generation's eval_return_mean (kept rows are the text they were
    written as: empty where the generation had no evaluation)."""
    value = rows[-1]["eval_return_mean"] if rows else None
    return None if value in (None, "") else float(value)


def _agreed(generation: int, infos: list[strategy.TellInfo]) -> strategy.TellInfo:
    """The update every replica applied, checked: one theta, and finite."""
    if len({info.theta_sha256 for info in infos}) != 1:
        shas = sorted({info.theta_sha256 for info in infos})
        raise ReplicaDivergenceError(f"generation {generation}: replicas disagree: {shas}")
    info = infos[0]
    norms = (info.theta_norm, info.update_norm, info.gradient_norm)
    if not all(math.isfinite(x) for x in norms):
        raise NonFiniteError(
            f"generation {generation}: the update is not finite (theta norm {norms[0]}, update "
            f"norm {norms[1]}, gradient norm {norms[2]}); stopped before it was checkpointed"
        )
    return info


def _checkpoint(backend: Backend, run: RunDir, driver: DriverState, config: Config) -> None:
    npz = checkpoint.npz_path(run.path, driver.generation)
    digest = backend.call("save_checkpoint", str(npz))  # replica 0 writes its own state
    checkpoint.write_manifest(
        run.path, driver, digest, asdict(config), rundir.versions(), config.checkpoint.keep
    )


def progress_row(
    driver: DriverState,
    done: Generation,
    info: strategy.TellInfo,
    cap: int,
    backend: Backend,
    seconds: float,
) -> dict[str, Any]:
    """One progress.csv row (columns: runlog.PROGRESS_COLUMNS), after `driver` counted it."""
    returns, evals = done.returns, done.evaluation
    return {
        "generation": driver.generation - 1,
        "frames": driver.frames,
        "steps": driver.steps,
        "episodes": driver.episodes,
        "wall_s": round(driver.wall_s, 3),
        "generation_s": round(seconds, 3),
        "frames_per_s": round(done.frames / seconds, 1),
        "pop_return_mean": float(returns.mean()),
        "pop_return_median": float(np.median(returns)),
        "pop_return_max": float(returns.max()),
        "pop_return_min": float(returns.min()),
        "pop_return_std": float(returns.std()),
        "pop_length_mean": float(done.lengths.mean()),
        "pop_truncated_frac": float(np.mean([r.episode.truncated for r in done.population])),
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
        "busy_frac": round(done.busy_s / (backend.workers * seconds), 4),
        "cpu_s": round(done.cpu_s, 3),
        "worker_failures": backend.failures(),
        "bytes_per_worker": int(np.mean(backend.traffic_bytes())),
        "maps": done.maps,
        "unused_episodes": done.unused_episodes,
        # the lengths' distribution, not only their mean: what a cluster's dealing depends on
        **{c: float(np.quantile(done.lengths, q)) for c, q in runlog.LENGTH_QUANTILES.items()},
    }


def _log_generation(row: dict[str, Any], config: Config) -> None:
    evaluation = row["eval_return_mean"]
    done = (row["generation"] + 1, row["frames"], row["wall_s"])
    log.info(
        "gen %4d | frames %11s | %6.0f fps | pop mean %7.1f max %7.1f | eval %s | cap %d | %.1fs"
        " | %s",
        row["generation"],
        f"{row['frames']:,}",
        row["frames_per_s"],
        row["pop_return_mean"],
        row["pop_return_max"],
        "   -  " if evaluation is None else f"{evaluation:7.1f}",
        row["episode_cap"],
        row["generation_s"],
        budget_line(*done, Budget.of(config)),
    )


def _evaluate(run_dir: Path) -> None:
    from es_atari.core.evaluation import evaluate_run

    report = evaluate_run(run_dir)
    log.info(
        "evaluation: %.1f +- %.1f over %d episodes (%s %s) -> %s",
        report["mean"],
        report["std"],
        len(report["scores"]),
        f"{report['frames']:,}",
        report["unit"],
        run_dir / runlog.EVAL_FILE,
    )
