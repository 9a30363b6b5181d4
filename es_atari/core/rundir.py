"""The run directory's lifecycle: new, resumed or refused; its checks, status and signals.

A run directory that already holds a run is resumed, never overwritten: from its newest valid
checkpoint, if its result-changing config is the same (es_atari/core/checkpoint.py), and a finished
run is not retrained. Before any training it is checked for writability and free disk space.
status.json always says how training ended (running, interrupted, failed or finished), so a
reader (the analysis, a sweep) never sees a dead run as running. SIGINT and SIGTERM ask for a
stop at the end of the current generation; a second SIGINT stops at once. So does SIGUSR2, the
signal a scheduler sends before it kills a job (submitit's default for Slurm's time limit and
preemption; $SUBMITIT_PREEMPT_SIGNAL names another): the run stops with a checkpoint, and a
handler that was there before (submitit's, which requeues the job) is called after it.

What the files hold is es_atari/core/runlog.py; this module decides when they are written.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import math
import os
import shlex
import shutil
import signal
import socket
import sys
import time
import traceback
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from es_atari.core import checkpoint, kinds, repair, runlog
from es_atari.core.config import Config, hydra_value, migrate_saved_config
from es_atari.core.progress import Budget
from es_atari.core.signals import Interrupted, ctrl_c_ignored
from es_atari.core.versions import versions

log = logging.getLogger("es_atari")

# What to tell the user to run to continue a run, when a wrapper started it (the Makefile sets it
# to its own `make reproduce ...` line); otherwise the Python command is built from the config.
CONTINUE_ENV = "ES_ATARI_CONTINUE"


class TrainingStopped(RuntimeError):
    """Training cannot go on (a worker died, a number went non-finite); one line for the user,
    with the last checkpoint and the command that continues."""


@dataclass
class RunDir:
    """An opened run directory: where it stands, and the one place its status is written."""

    path: Path
    status: dict[str, Any]
    resume: dict[str, Any] | None  # the newest valid checkpoint's manifest; None: from scratch
    # This start's command-line overrides: the command that continues it repeats what the
    # user just typed (its backend included); None: those its first start saved.
    overrides: list[str] | None = None

    def set_status(self, **fields: Any) -> None:
        self.status.update(fields, updated=time.time())
        runlog.write_json(self.path / runlog.STATUS_FILE, self.status)

    def resume_command(self) -> str:
        """The command line that continues this run."""
        if given := os.environ.get(CONTINUE_ENV):
            return given  # the command the run was started by (Makefile: `make reproduce`)
        return self.command(self.path)

    def command(self, run_dir: Path) -> str:
        """The Python command line of this run's overrides, in `run_dir`."""
        args = self.overrides
        if args is None:
            try:
                saved = OmegaConf.load(self.path / runlog.CONFIG_DIR / "overrides.yaml")
                args = [str(o) for o in saved]
            except (OSError, ValueError):
                args = []
        args = [a for a in args if not a.startswith("hydra.run.dir=")]
        if any(a.startswith("+sweep=") for a in args) and "hydra.mode=RUN" not in args:
            args.append("hydra.mode=RUN")  # one job of a sweep: this job alone
        # The saved overrides are Hydra's own strings (a quoted value stays quoted); the path
        # is not: a sweep job's ends in seed=<n>, and Hydra reads a bare '=' as a syntax error.
        args.append(f"hydra.run.dir={hydra_value(str(run_dir))}")
        python = os.path.relpath(sys.executable)  # the venv's, which a bare `python` may not be
        python = sys.executable if python.startswith("..") else python
        return shlex.join([python, "-m", "es_atari", *args])

    def last_checkpoint_note(self) -> str:
        """What is left to continue from, and the command that does, when there is one."""
        latest = checkpoint.latest_valid(self.path)
        if latest is not None:
            return (
                f"the last checkpoint (generation {latest['generation']}) is intact. "
                f"Continue with: {self.resume_command()}"
            )
        if runlog.logged_generations(self.path) == 0:
            return f"nothing was trained yet. Start it again with: {self.resume_command()}"
        # open_run refuses logged generations without a checkpoint: their log is all that is left
        return (
            f"{self.path} has no intact checkpoint (none was copied with it, or all are "
            "damaged), so it cannot be continued; run the same command with another "
            "hydra.run.dir to start again"
        )

    @contextlib.contextmanager
    def outcome_recorded(self) -> Iterator[None]:
        """Record in status.json how training ended, if it ended by an exception. A write of
        the run's own that fails (disk full, read-only, permission, quota), in this process
        or in a worker, ends as one line: what failed, the last checkpoint, the command that
        continues; when status.json cannot record it either, the line says so, and the next
        start reads the run as interrupted."""
        try:
            yield
        except Interrupted as e:
            unrecorded = self._record("interrupted")
            log.warning("%s", e.what)
            if unrecorded:
                log.warning("%s", unrecorded)
            if e.chained is not None:  # e.g. submitit: requeue the job, then exit
                log.warning(
                    "passing %s on to the handler it had before", signal.Signals(e.signum).name
                )
                e.chained(e.signum, None)
            raise
        except runlog.WriteError as e:  # the backend's own process wrote it (serial), or we did
            line = f"{e}; {self.last_checkpoint_note()}"
            self.status["error"] = line
            raise TrainingStopped(self._with_record(line, self._record("failed"))) from None
        except BaseException as e:
            state = "interrupted" if isinstance(e, KeyboardInterrupt) else "failed"
            self.status["error"] = f"{type(e).__name__}: {e}".splitlines()[0]
            if state == "failed":
                self.status["traceback"] = traceback.format_exc()
                if worker := _worker_traceback(e):
                    self.status["worker_traceback"] = worker
            unrecorded = self._record(state)
            if unrecorded and isinstance(e, TrainingStopped):
                raise TrainingStopped(self._with_record(str(e), unrecorded)) from None
            if unrecorded:
                log.warning("%s", unrecorded)
            raise

    def _record(self, state: str) -> str | None:
        """status.json says `state`; else why it could not (its write failed)."""
        with ctrl_c_ignored():
            try:
                self.set_status(state=state)
            except OSError as e:
                return (
                    f"status.json could not record it ({e.strerror or e}), so the next start "
                    "reads the run as interrupted"
                )
        return None

    def _with_record(self, line: str, unrecorded: str | None) -> str:
        """`line` with what status.json could not record, before the command that continues
        (which stays last, to be copied)."""
        if unrecorded is None:
            return line
        note = self.last_checkpoint_note()
        if line.endswith(note):
            return f"{line[: -len(note)]}{unrecorded}; {note}"
        return f"{line}; {unrecorded}"


def open_run(
    run_dir: Path, config: Config, hydra_files: dict[str, str], n_params: int
) -> RunDir | None:
    """Start a new run in `run_dir`, or prepare to resume the one it holds; refuse a directory
    that holds something else. None if the run is already finished under this budget.

    Everything that can refuse comes first, so that a refused start changes nothing; then the
    start clears what earlier starts left half-done (temporary files, checkpoints past the one
    it continues from) and rebuilds what is damaged, each with a line."""
    overrides = _overrides(hydra_files)
    if not runlog.is_run_dir(run_dir):
        _check_writable(run_dir, config, n_params, overrides)
        repair.remove_leftovers(run_dir)
        for name, text in hydra_files.items():
            runlog.write_text(run_dir / runlog.CONFIG_DIR / name, text)
        status: dict[str, Any] = {"generation": -1, "frames": 0, "started": time.time()}
        run = RunDir(run_dir, status, None, overrides)
        run.set_status(state="running")
        return run

    resume = _resume_point(run_dir, config)
    logged = runlog.read_progress(run_dir / runlog.PROGRESS_FILE)
    notes: list[str] = []  # said once the start goes ahead
    damaged: list[str] = []  # files kept as <name>.damaged before they are rewritten
    redo = resume is not None and resume["generation"] > len(logged.rows)
    if redo:
        assert resume is not None
        resume, note = repair.redo_point(
            run_dir, resume, logged, RunDir(run_dir, {}, None, overrides)
        )
        notes.append(note)
        damaged += [runlog.PROGRESS_FILE] if logged.damage else []
    status, rebuilt = repair.read_status(run_dir, logged, resume)
    if rebuilt:
        notes.append(rebuilt)
        damaged.append(runlog.STATUS_FILE)
    if (
        not redo
        and status.get("state") == "finished"
        and Budget.of(config).met(status.get("generation", -1) + 1, status.get("frames", 0))
    ):
        if rebuilt:  # nothing else to do: the status is written as rebuilt
            repair.keep_damaged(run_dir, damaged)
            log.warning("%s", rebuilt)
            runlog.write_json(run_dir / runlog.STATUS_FILE, {**status, "updated": time.time()})
        log.info("%s: already finished at %s frames; not retrained", run_dir, status["frames"])
        return None
    logged_rows = runlog.logged_generations(run_dir)
    if resume is None and logged_rows:
        # Training from scratch would rewrite progress.csv from generation 0. This is a run
        # copied without its checkpoints (they are never committed) or with all of them
        # damaged: its log is all that is left of it.
        raise runlog.RunDirError(
            f"run directory {run_dir} has {logged_rows} logged generations but no valid "
            f"checkpoint in {run_dir / runlog.CHECKPOINT_DIR}; nothing was changed. "
            "Restore its checkpoints to continue it, or choose another hydra.run.dir"
        )
    _check_writable(run_dir, config, n_params, overrides)
    if status.get("state") == "running":
        notes.append(
            f"{run_dir / runlog.STATUS_FILE} says running, but no process holds the run: its "
            "last start ended without recording how (it was killed, or its own writes failed); "
            "read as interrupted"
        )
    info_damage = repair.run_info_damage(run_dir, resume)
    if info_damage is not None:
        damaged += [runlog.RUN_FILE] if (run_dir / runlog.RUN_FILE).exists() else []

    # The start goes ahead: from here on it writes.
    repair.remove_leftovers(run_dir)
    repair.keep_damaged(run_dir, damaged)
    for note in notes:
        log.warning("%s", note)
    repair.prune_at_start(run_dir, resume, config.checkpoint.keep)
    if info_damage is not None:
        repair.rebuild_run_info(run_dir, config, n_params, resume, status, info_damage)
    stamp = time.strftime("%Y%m%d-%H%M%S")
    runlog.write_text(
        run_dir / runlog.CONFIG_DIR / f"resumed-{stamp}.yaml", hydra_files["config.yaml"]
    )
    log.info("resuming %s from generation %d", run_dir, resume["generation"] if resume else 0)
    for stale in ("error", "traceback"):
        status.pop(stale, None)
    status.setdefault("started", time.time())
    run = RunDir(run_dir, status, resume, overrides)
    run.set_status(state="running", resumed=status.get("resumed", 0) + 1)
    return run


def _overrides(hydra_files: dict[str, str]) -> list[str] | None:
    """This start's command-line overrides (Hydra's overrides.yaml), if it gave them."""
    if "overrides.yaml" not in hydra_files:
        return None
    try:
        return [str(o) for o in OmegaConf.create(hydra_files["overrides.yaml"])]
    except (ValueError, TypeError):
        return None


def write_run_info(
    run: RunDir, config: Config, fields: dict[str, Any], n_params: int, **extra: Any
) -> None:
    """run.json: what was run, on what, with what (written once, before the replicas start).
    `fields`: the kind's description of its target (the game and its ALE id, the task and its
    sizes)."""
    runlog.write_json(
        run.path / runlog.RUN_FILE,
        {
            **fields,
            "kind": kinds.kind_name(config),
            "unit": kinds.of(config).unit,  # what progress.csv's frames count
            "n_params": n_params,
            "seed": config.seed,
            "budget": config.budget.name,
            "backend": config.backend.name,
            **extra,
            "versions": versions(),
            "host": socket.gethostname(),
            "cpus": os.cpu_count(),
            "command": sys.argv,
            "started": run.status["started"],
        },
    )


def _check_writable(
    run_dir: Path, config: Config, n_params: int, overrides: list[str] | None
) -> None:
    """Refuse, before any training, a directory that cannot hold this run's checkpoints.

    What the run will add is judged, not what it holds: at its fullest it holds keep + 1
    checkpoints (the newest written before the oldest is removed), the final parameters and
    its logs. Its own checkpoints and the leftovers of interrupted writes are counted as space
    it reuses: a start removes the leftovers and the checkpoints beyond `keep`."""
    if (why := runlog.unwritable(run_dir)) is not None:
        raise runlog.RunDirError(
            f"run directory {run_dir} is not writable: {why}; nothing was changed. Make it "
            "writable (or free its disk), then run the same command again"
        )
    keep = config.checkpoint.keep
    extra = kinds.of(config).checkpoint_bytes(config)  # what the kind stores beside the state
    per_checkpoint = 3 * 4 * n_params + extra  # theta and Adam's two moments, float32
    logs = 64 << 20

    def need(kept: int) -> int:
        return (kept + 1) * per_checkpoint + 4 * n_params + logs

    own = {p for p in (run_dir / runlog.CHECKPOINT_DIR).glob("ckpt-*") if p.is_file()}
    reusable = sum(p.stat().st_size for p in own | set(runlog.leftovers(run_dir)))
    free = shutil.disk_usage(run_dir).free
    if free + reusable >= need(keep):
        return
    mb = 2**20
    held = f", {reusable / mb:,.0f} MB of it in its own files" if reusable else ""
    short = math.ceil((need(keep) - free - reusable) / mb)
    fewer = ""
    if keep > 1 and free + reusable >= need(1):
        run = RunDir(run_dir, {}, None, overrides)
        fewer = f", or keep fewer checkpoints: {run.command(run_dir)} checkpoint.keep=1"
    raise runlog.RunDirError(
        f"run directory {run_dir} has {free / mb:,.0f} MB free; its checkpoints need "
        f"{need(keep) / mb:,.0f} MB (checkpoint.keep={keep}: up to {keep + 1} checkpoints of "
        f"{per_checkpoint / mb:,.1f} MB, the final parameters and {logs // mb} MB for logs"
        f"{held}); nothing was changed. Free {short:,.0f} MB on its disk (docs/usage.md "
        f"says what a run directory may lose) and run the same command again{fewer}"
    )


def _resume_point(run_dir: Path, config: Config) -> dict[str, Any] | None:
    """For an existing run: refuse a changed config; return its newest valid checkpoint."""
    saved_path = run_dir / runlog.CONFIG_DIR / "config.yaml"
    if not saved_path.exists():
        raise runlog.RunDirError(
            f"run directory {run_dir} holds files but no .hydra/config.yaml; nothing was "
            "changed. Choose another hydra.run.dir"
        )
    saved = migrate_saved_config(OmegaConf.to_container(OmegaConf.load(saved_path)))
    differences = checkpoint.config_differences(saved, dataclasses.asdict(config))
    if differences and not config.resume.allow_config_change:
        raise runlog.RunDirError(
            f"run directory {run_dir} holds a run with a different config; nothing was changed. "
            f"Differing keys: {'; '.join(differences)}. Pass resume.allow_config_change=true "
            "to continue it anyway, or choose another hydra.run.dir"
        )
    if differences:
        log.warning("resuming with a changed config: %s", "; ".join(differences))
    return checkpoint.latest_valid(run_dir)


def _worker_traceback(e: BaseException) -> str:
    """The traceback a worker sent with its failure (WorkerError.details), found along the
    chain of what the driver raised: status.json keeps it beside the driver's own."""
    seen: set[int] = set()
    cause: BaseException | None = e
    while cause is not None and id(cause) not in seen:
        seen.add(id(cause))
        if details := getattr(cause, "details", ""):
            return str(details)
        cause = cause.__cause__ or cause.__context__
    return ""
