"""`python -m es_atari game=Pong budget=smoke backend=pool backend.workers=2 seed=0`"""

from __future__ import annotations

import contextlib
import logging
import os
import shlex
import signal
import sys
import threading
from collections.abc import Iterator
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf

from es_atari.core import kinds
from es_atari.core.config import (
    CONF_DIR,
    ConfigError,
    compose,
    register_configs,
    to_config,
    unreadable_override,
)
from es_atari.core.lock import remove_unused
from es_atari.core.runlog import CONFIG_DIR, RunDirError, is_run_dir

register_configs()


def _hydra_files() -> dict[str, str]:
    hc = HydraConfig.get()
    return {
        "hydra.yaml": OmegaConf.to_yaml(OmegaConf.create({"hydra": OmegaConf.to_container(hc)})),
        "overrides.yaml": OmegaConf.to_yaml(list(hc.overrides.task)),
    }


# The modes of the jobs main() ran in this process (Hydra clears its config after each job).
_MODES: set[RunMode | None] = set()  # HydraConfig's mode is Optional


@hydra.main(version_base="1.3", config_path=str(CONF_DIR), config_name="config")
def main(cfg: DictConfig) -> None:
    from es_atari.core.loop import train

    run_dir = Path(HydraConfig.get().runtime.output_dir)
    _MODES.add(HydraConfig.get().mode)
    # A log file that cannot be written (its disk is full) must not print a traceback for
    # every line: the run's own failed write says what failed, in one line.
    logging.raiseExceptions = False
    fresh = not is_run_dir(run_dir)
    from es_atari.core.evaluation import EvaluationError
    from es_atari.core.rundir import Interrupted, RunDir, TrainingStopped

    stopping = _stopping_marker()
    if stopping is not None and stopping.exists():
        print(f"not started: the sweep is stopping ({stopping} exists)", file=sys.stderr)
        return
    try:
        # Parsed once, here: an interpolation that fails is a ConfigError before anything is
        # written, and the loop is handed the typed Config
        config = to_config(cfg)
        files = {"config.yaml": OmegaConf.to_yaml(cfg, resolve=True), **_hydra_files()}
        with _stop_when_marked(stopping):
            train(config, run_dir, files)
    except TrainingStopped as e:
        print(f"error: {e}", file=sys.stderr)
        _job_failed(1)
    except Interrupted as e:
        _stopped()
        print(f"Continue with: {e.command}", file=sys.stderr)  # the log said what stopped it
        if stopping is None:
            sys.exit(128 + e.signum)
        # a job of a parallel sweep returns: joblib would answer an exit by killing the jobs
        # that are still finishing their generation (_ParallelStop)
    except KeyboardInterrupt:
        _stopped()
        note = RunDir(run_dir, {}, None, _typed()).last_checkpoint_note()
        print(f"stopped at once; {note}", file=sys.stderr)
        sys.exit(130)
    except (ConfigError, RunDirError, EvaluationError) as e:
        print(f"error: {e}", file=sys.stderr)
        # Hydra made the directory (and its log) before we could check the config: remove it if
        # it is ours and empty of results, so a refused command leaves nothing behind; never one
        # another process holds (remove_unused takes its lock first, or touches nothing).
        if fresh and not is_run_dir(run_dir) and not (run_dir / CONFIG_DIR).exists():
            job_log = f"{HydraConfig.get().job.name}.log"
            if remove_unused(run_dir, {job_log}):
                with contextlib.suppress(OSError):  # and the date folder Hydra made, if empty
                    run_dir.parent.rmdir()
        _job_failed(2)
    except OSError as e:  # a write of the run's own outside training (its start, the evaluation)
        note = RunDir(run_dir, {}, None, _typed()).last_checkpoint_note()
        print(f"error: {e}; {note}", file=sys.stderr)
        _job_failed(1)


def _typed() -> list[str]:
    """The overrides of this command line (the command that continues repeats them)."""
    return [str(o) for o in HydraConfig.get().overrides.task]


def _stopped() -> None:
    """The run has stopped and status.json says so: a further Ctrl-C during the exit (a few
    seconds while the workers and the libraries shut down) has nothing left to stop, and would
    only print a traceback."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


STOPPING_FILE = ".stopping"  # in a parallel sweep's directory: the sweep was asked to stop


def _stopping_marker() -> Path | None:
    """In a job of a sweep whose jobs run side by side (hydra-joblib-launcher), the file whose
    presence means the sweep is stopping (_ParallelStop); None in any other run."""
    hc = HydraConfig.get()
    if hc.mode != RunMode.MULTIRUN or "joblib" not in str(hc.launcher.get("_target_", "")):
        return None
    return Path(hc.sweep.dir) / STOPPING_FILE


@contextlib.contextmanager
def _stop_when_marked(marker: Path | None) -> Iterator[None]:
    """In a job of a parallel sweep, the sweep's stop marker appearing acts as a SIGTERM to this
    job's training loop: a signal sent to the sweep's process alone (`kill PID`, a scheduler's)
    then stops the running jobs too, each after its generation with a checkpoint. After the
    group's own Ctrl-C it adds nothing. Asked in-process (signals.request_stop), not by a signal
    to this process: one that lands after the loop has put the default handlers back kills the
    job (joblib then reports its worker terminated)."""
    if marker is None:
        yield
        return
    from es_atari.core.signals import request_stop

    done = threading.Event()

    def watch() -> None:
        while not done.wait(1.0):
            # not yet running: asked again a second later; ended: nothing left to stop
            if marker.exists() and request_stop(signal.SIGTERM):
                return

    watcher = threading.Thread(target=watch, name="sweep-stop-marker", daemon=True)
    watcher.start()
    try:
        yield
    finally:
        done.set()
        watcher.join()


class _ParallelStop:
    """Ctrl-C in a sweep whose jobs run side by side in other processes (joblib). The jobs get
    the signal too (one process group) and stop at the end of their generation with a
    checkpoint. This process must neither cut them short (on KeyboardInterrupt joblib kills its
    workers) nor start the jobs still queued: it records the stop in the sweep directory, where a
    job looks before it starts and a running job looks once a second (_stop_when_marked), and
    ends once the running jobs have. A second Ctrl-C stops at once."""

    def __init__(self, sweep_dir: Path) -> None:
        self.marker = sweep_dir / STOPPING_FILE
        self.marker.unlink(missing_ok=True)  # from a stopped run of this sweep
        self.signum: int | None = None
        for signum in (signal.SIGINT, signal.SIGTERM):
            signal.signal(signum, self._handle)

    @classmethod
    def install(cls, argv: list[str]) -> _ParallelStop | None:
        """Installed for a parallel sweep (a launcher named on the command line that is
        joblib's), else None."""
        if not any("launcher" in a for a in argv) or any(
            a.startswith("-") and a not in ("-m", "--multirun") for a in argv
        ):
            return None
        cfg = compose([a for a in argv if not a.startswith("-")], with_hydra=True)
        multirun = cfg.hydra.mode == RunMode.MULTIRUN or bool({"-m", "--multirun"} & set(argv))
        if not multirun or "joblib" not in str(cfg.hydra.launcher.get("_target_", "")):
            return None
        return cls(Path(cfg.hydra.sweep.dir))

    def _handle(self, signum: int, _frame: object) -> None:
        if self.signum is not None and signum == signal.SIGINT:
            raise KeyboardInterrupt
        self.signum = signum
        self.marker.parent.mkdir(parents=True, exist_ok=True)
        self.marker.touch()
        print(
            f"{signal.Signals(signum).name}: the running jobs stop after their generation, with "
            "a checkpoint, and no other job starts (Ctrl-C again: stop now)",
            file=sys.stderr,
            flush=True,
        )

    @property
    def stopped(self) -> bool:
        return self.signum is not None

    def finish(self) -> int:
        """After the running jobs have stopped: the exit status, 128 + the signal."""
        assert self.signum is not None
        self.marker.unlink(missing_ok=True)
        print(
            f"sweep stopped by {signal.Signals(self.signum).name}; the same command continues it",
            file=sys.stderr,
        )
        return 128 + self.signum


def _job_failed(code: int) -> None:
    """Exit with `code`, unless this is one job of a sweep: its other jobs are independent runs
    (as they are under Slurm), so they go on, and the sweep's end names every job that did not
    finish (`_sweep_outcome`). A signal still stops the whole sweep."""
    if HydraConfig.get().mode != RunMode.MULTIRUN:
        sys.exit(code)
    print("(the sweep goes on with its other jobs)", file=sys.stderr)


def _sweep_outcome(argv: list[str]) -> int:
    """After a sweep: 1, with one line naming them, if any of its jobs did not finish; else 0.
    A single run ends in main() itself."""
    flags = {a for a in argv if a.startswith("-")}
    if flags - {"-m", "--multirun"}:
        return 0  # --help, --cfg, ...: nothing was run
    from es_atari import sweep

    overrides = [a for a in argv if not a.startswith("-")]
    if _MODES:  # the job(s) ran in this process: their mode says, with no compose
        if RunMode.MULTIRUN not in _MODES:
            return 0
    elif not flags and not sweep.is_multirun(overrides):  # jobs ran elsewhere (joblib, Slurm)
        return 0
    found = sweep.jobs(overrides)
    states = [(job, sweep.job_state(job.run_dir)["state"]) for job in found]
    left = [f"{' '.join(job.overrides)} ({state})" for job, state in states if state != "done"]
    if not left:
        return 0
    named = ", ".join(left[:10]) + (f" and {len(left) - 10} more" if len(left) > 10 else "")
    status = shlex.join(["python", "-m", "es_atari.sweep", "status", *overrides])
    print(
        f"error: {len(left)} of {len(found)} jobs did not finish: {named}. Each one's error is "
        f"above; {status} shows every job's state",
        file=sys.stderr,
    )
    return 1


def _preflight(argv: list[str]) -> None:
    """Hydra creates the run directory before any code of ours runs; a directory that cannot be
    created would end in Hydra's traceback hint. Check an explicit hydra.run.dir first."""
    for arg in argv:
        if arg.startswith("hydra.run.dir="):
            path = Path(arg.split("=", 1)[1].strip("'\""))
            if "${" in str(path):
                return
            ancestor = path
            while not ancestor.exists() and ancestor != ancestor.parent:
                ancestor = ancestor.parent
            if not ancestor.is_dir() or not os.access(ancestor, os.W_OK):
                print(
                    f"error: run directory {path} is not writable: {ancestor} is not a "
                    "writable directory",
                    file=sys.stderr,
                )
                sys.exit(2)


def _precheck(argv: list[str]) -> None:
    """Compose the config once before Hydra does, so that a misspelt key, a value of the wrong
    type or an unknown option is refused in one line (Hydra's own message spans several)."""
    if any(arg.startswith("-") for arg in argv):
        return  # --help, --cfg, --multirun, ...: Hydra's own business
    from hydra.errors import HydraException
    from omegaconf.errors import OmegaConfBaseException

    # hydra.* included: a run directory ending in seed=<n> is the usual slip
    if (unreadable := unreadable_override(argv)) is not None:
        print(f"error: {unreadable}", file=sys.stderr)
        sys.exit(2)
    try:
        compose([a for a in argv if not a.lstrip("+~").startswith("hydra")])
    except (HydraException, OmegaConfBaseException) as e:
        parts: list[str] = []
        for err in (e, e.__cause__):
            lines = [ln.strip().rstrip(".") for ln in str(err or "").splitlines() if ln.strip()]
            stop = ("Config search path", "full_key:", "To append to your config")
            cut = next((k for k, ln in enumerate(lines) if ln.startswith(stop)), None)
            parts += [ln for ln in lines[:cut] if ln not in parts]
        env = next((a.partition("=")[2] for a in argv if a.startswith("env=")), None)
        if env in kinds.names() and env != kinds.DEFAULT[0]:  # the other groups must follow
            parts.append(f"a {env} run is chosen by {kinds.choice(kinds.get(env))}")
        print(f"error: {'; '.join(parts).replace(':;', ':')}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    _preflight(sys.argv[1:])
    _precheck(sys.argv[1:])
    parallel_stop = _ParallelStop.install(sys.argv[1:])
    main()
    if parallel_stop is not None and parallel_stop.stopped:
        sys.exit(parallel_stop.finish())
    sys.exit(_sweep_outcome(sys.argv[1:]))
