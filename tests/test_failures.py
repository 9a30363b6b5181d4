"""What goes wrong: a worker that dies or misunderstands, numbers that go non-finite, and old
run directories that must still load."""

from __future__ import annotations

import functools
import os
import signal
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from es_atari.atari import files as atari_files
from es_atari.core import checkpoint, runlog, strategy
from es_atari.core.backends import WorkerError, make_backend
from es_atari.core.backends.recovery import Deadline
from es_atari.core.config import load_run_config, to_config
from es_atari.core.kinds import kind_name
from es_atari.core.loop import train
from es_atari.core.rundir import TrainingStopped
from es_atari.core.runlog import logged_generations

from . import test_resume
from .conftest import BASE, ROOT, command, make_config, pool_worker_pids, shas
from .workers import Counter, restart

reference = test_resume.reference  # the uninterrupted 6-generation smoke run (a fixture)


class Sleeper:
    """A worker whose tasks take as long as they say; it answers with its task."""

    def __init__(self, tag: str) -> None:
        self.tag = tag

    def run(self, seconds: float) -> tuple[str, float]:
        time.sleep(seconds)
        return self.tag, seconds


@pytest.fixture
def pool():
    backend = make_backend("pool", functools.partial(Sleeper, "w"), 2)
    yield backend
    backend.close()


def test_pool_map_keeps_task_order_whatever_finishes_first(pool):
    tasks = [0.3, 0.0, 0.2, 0.0, 0.1]
    assert pool.map(tasks) == [("w", t) for t in tasks]
    assert pool.broadcast("run", 0.0) == [("w", 0.0), ("w", 0.0)]


def test_unknown_message_kind_and_unknown_method_are_errors(pool):
    worker = pool._workers[0]
    worker.send(("bogus", 1))
    with pytest.raises(WorkerError, match=r"unknown message kind 'bogus'; valid: run, call, stop"):
        worker.recv()
    with pytest.raises(WorkerError, match=r"Sleeper has no method 'nope'"):
        pool._workers[1].send(("call", "nope"))
        pool._workers[1].recv()


class Raiser:
    """A worker whose task fails in a generator, as a replica's code might."""

    def run(self, task: int) -> int:
        return sum(self._exhausted(task))

    def _exhausted(self, task: int):
        yield next(iter(()))  # StopIteration inside a generator: a RuntimeError (PEP 479)


def test_a_workers_traceback_reaches_status_json_not_only_its_one_line(tmp_path):
    from es_atari.core.backends.ray_cluster import error_of
    from es_atari.core.rundir import RunDir

    backend = make_backend("pool", Raiser, 1)
    try:
        with pytest.raises(WorkerError) as raised:
            backend.map([1])
    finally:
        backend.close()
    failure = raised.value
    assert str(failure).endswith("failed: RuntimeError: generator raised StopIteration")
    assert "in _exhausted" in failure.details and "\n" not in str(failure)
    # a node pool's actor passes it on: the driver keeps the replica's traceback, not its own
    relayed = error_of("actor 0", None, failure)
    assert relayed.details == failure.details and "actor 0 failed: WorkerError" in str(relayed)
    run = RunDir(tmp_path, {}, None, [])
    with pytest.raises(TrainingStopped), run.outcome_recorded():
        raise TrainingStopped(f"{relayed}; the last checkpoint") from relayed
    status = runlog.read_json(tmp_path / runlog.STATUS_FILE)
    assert status["state"] == "failed" and "\n" not in status["error"]
    assert status["worker_traceback"] == failure.details


def test_a_silent_worker_is_killed_at_the_deadline_not_waited_for():
    backend = make_backend("pool", functools.partial(Sleeper, "w"), 2, deadline=Deadline(1.0))
    try:
        victim = backend._workers[1]
        os.kill(victim.process.pid, signal.SIGSTOP)  # alive, and never answering
        started = time.monotonic()
        with pytest.raises(WorkerError) as e:
            backend.map([0.1] * 4)
        assert time.monotonic() - started < 10  # the deadline, not forever
        assert str(e.value).startswith(f"worker 1 (pid {victim.process.pid}) was silent for 1 s")
        assert not victim.process.is_alive()
    finally:
        backend.close()


def test_a_workers_first_task_may_take_its_warm_up_too():
    """An evaluation's first episode renders the video: far longer than the episodes the other
    worker answers meanwhile. A worker's first task has the first deadline, so it is not
    killed as hung by a deadline that the others' short answers set."""
    deadline = Deadline(factor=2, minimum=0.5, first=60)
    backend = make_backend("pool", functools.partial(Sleeper, "w"), 2, deadline=deadline)
    try:
        results = backend.map([4.0] + [0.05] * 12)  # 5 x 0.05 s: 0.5 s, well under 4 s
        assert [r[1] for r in results] == [4.0] + [0.05] * 12
        assert backend._recovery.failures == 0
    finally:
        backend.close()


def test_the_deadline_is_a_few_median_answers_of_its_phase():
    deadline = Deadline(factor=5, minimum=60, first=600)
    assert deadline.seconds() == 600 and not deadline.known()  # nothing timed yet
    deadline.timed(2.0)
    assert deadline.seconds() == 60  # 5 x 2 s, at least 60
    for seconds in (30.0, 20.0):
        deadline.timed(seconds)
    assert deadline.seconds() == 100  # 5 x the median, 20 s: one slow answer does not rule
    deadline.timed(1000.0, "tell")  # each phase its own
    assert deadline.seconds("tell") == 5000 and deadline.seconds() == 100
    assert deadline.seconds("save_checkpoint") == 600  # none timed: the first
    assert Deadline(fixed=5.0, first=600).seconds("tell") == 5.0


@pytest.mark.parametrize("backend", ["pool", "ray"])
def test_a_backend_built_without_a_run_config_takes_the_configured_deadlines(backend):
    """The deadlines' defaults have one home (config.yaml's backend block): a run's config and
    a backend that a tool builds without one (the evaluation's pool, the benchmarks) agree."""
    be = to_config(make_config(*BASE, f"backend={backend}")).backend
    unset = Deadline()
    assert (unset.fixed, unset.factor, unset.minimum, unset.first) == (
        be.deadline_s,
        be.deadline_factor,
        be.deadline_min_s,
        be.deadline_first_s,
    )


def test_a_killed_worker_is_an_error_naming_it_not_a_hang(pool):
    victim = pool._workers[1]
    victim.process.kill()
    with pytest.raises(WorkerError) as e:
        pool.map([0.5, 0.5, 0.5])
    assert str(e.value) == f"worker 1 (pid {victim.process.pid}) died with exit status -9 (SIGKILL)"


@pytest.fixture
def counters():
    backend = make_backend("pool", Counter, 2, max_failures=2, restart=restart)
    yield backend
    backend.close()


def test_a_worker_that_dies_is_replaced_and_brought_to_the_others_state(tmp_path, counters):
    pids = [w.process.pid for w in counters._workers]
    assert counters.broadcast("add", 5) == [5, 5]
    counters.call("checkpoint", 5)  # replacements start at 5 and replay what follows
    assert counters.broadcast("add", 2) == [7, 7]
    tasks = [("sleep", i) for i in range(6)]
    tasks[3] = ("die", str(tmp_path / "a"))
    assert counters.map(tasks) == [(7, t) for t in tasks]  # the lost task dealt again
    assert counters.failures() == 1 and counters.failures() == 0
    assert len({w.process.pid for w in counters._workers} - set(pids)) == 1
    # a death during a broadcast: the replacement replays the ones before, then answers
    assert counters.broadcast("add", 1, str(tmp_path / "b")) == [8, 8]
    assert counters.failures() == 1
    assert counters.map([("sleep", 0)] * 4) == [(8, ("sleep", 0))] * 4


def test_a_replacement_that_disagrees_and_too_many_deaths_stop_in_one_line(tmp_path, counters):
    counters.broadcast("add", 5)
    counters.call("checkpoint", 4)  # a wrong restart point: replaying what follows catches it
    counters.broadcast("add", 1)
    with pytest.raises(WorkerError, match=r"^worker \d \(pid \d+\) disagrees with the live"):
        # Caught when the replacement has replayed: during the map if it joins that soon (a
        # forked worker starts in milliseconds), else before the next broadcast.
        counters.map([("die", str(tmp_path / "a")), ("sleep", 0)])
        counters.broadcast("add", 1)
    counters.close()
    backend = make_backend("pool", Counter, 2, max_failures=1)
    try:
        with pytest.raises(WorkerError) as e:
            backend.map([("die", str(tmp_path / m)) for m in "xy"])
        expected = "(SIGKILL); 2 worker failures in one generation, more than backend."
        assert expected + "max_failures_per_generation=1" in str(e.value)
    finally:
        backend.close()


def _kill_a_worker_after(
    proc: subprocess.Popen, run_dir: Path, generations: int, signum: int = signal.SIGKILL
) -> list[int]:
    """Send `signum` (SIGKILL; SIGSTOP: alive and silent) to one of the run's worker processes
    once `generations` rows are logged (the next generation under way); the pid, in a list the
    thread fills."""
    killed: list[int] = []

    def kill() -> None:
        deadline = time.time() + 240
        while (
            time.time() < deadline
            and logged_generations(run_dir) < generations
            and proc.poll() is None
        ):
            time.sleep(0.05)
        time.sleep(0.3)
        workers = pool_worker_pids(proc.pid)
        if workers and proc.poll() is None:
            killed.append(workers[-1])
            os.kill(workers[-1], signum)

    threading.Thread(target=kill, daemon=True).start()
    return killed


def _signalled_run(tmp_path: Path, signum: int, *extra: str) -> tuple[Path, str, int]:
    """The 6-generation smoke run on 2 workers, one of them sent `signum` during generation 2;
    its directory, output and the pid signalled. It ends as the uninterrupted run, with the
    failure counted once."""
    d = tmp_path / "run"
    cmd = [*command(d, "budget.generations=6", "backend.workers=2", *extra)]
    proc = subprocess.Popen(
        cmd, cwd=ROOT, text=True, stdout=subprocess.PIPE, stderr=subprocess.STDOUT
    )
    signalled = _kill_a_worker_after(proc, d, 2, signum)
    out, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, out[-2000:]
    assert signalled, "no worker was signalled"
    df = pd.read_csv(d / runlog.PROGRESS_FILE)
    assert df["worker_failures"].sum() == 1, df["worker_failures"].tolist()
    return d, out, signalled[0]


def test_a_pool_worker_killed_mid_run_changes_no_parameter(tmp_path, reference):
    """SIGKILL: the theta_sha256 column of the uninterrupted run, the failure logged."""
    d, out, pid = _signalled_run(tmp_path, signal.SIGKILL)
    assert shas(d) == shas(reference)
    (line,) = [x for x in out.splitlines() if f"(pid {pid}) died" in x]
    assert "dealt again" in line and "started in its place" in line


def test_a_pool_worker_stopped_mid_run_costs_one_failure_and_the_deadline(tmp_path, reference):
    """SIGSTOP, not SIGKILL: the worker is alive and never answers. Past backend.deadline_s it
    is killed and replaced, its task dealt again: the uninterrupted run's parameters."""
    d, out, pid = _signalled_run(tmp_path, signal.SIGSTOP, "backend.deadline_s=20")
    assert shas(d) == shas(reference)
    (line,) = [x for x in out.splitlines() if f"(pid {pid}) was silent for" in x]
    assert "killed as hung" in line and "dealt again" in line


def _nan_step(adam, grad, params):
    step, state = strategy_adam_step(adam, grad, params)
    return np.full_like(step, np.nan), state


strategy_adam_step = strategy.adam_step


@pytest.mark.parametrize("where", ["update", "return"])
def test_non_finite_numbers_stop_the_run_before_they_are_checkpointed(tmp_path, monkeypatch, where):
    from es_atari.atari import replica
    from es_atari.atari.rollout import run_episode

    d = tmp_path / "run"
    train(make_config(*BASE, "backend=serial", "budget.generations=1"), d)
    assert checkpoint.latest_valid(d)["generation"] == 1
    if where == "update":
        monkeypatch.setattr(strategy, "adam_step", _nan_step)
        needle = "generation 1: the update is not finite"
    else:

        def nan_episode(*args, **kwargs):
            episode = run_episode(*args, **kwargs)
            return type(episode)(float("nan"), episode.steps, episode.frames, episode.truncated)

        monkeypatch.setattr(replica, "run_episode", nan_episode)
        needle = "generation 1: member 0's return is nan; stopped before the update"
    config = make_config(*BASE, "backend=serial", "budget.generations=3")
    with pytest.raises(TrainingStopped, match=needle) as e:
        train(config, d)
    assert "the last checkpoint (generation 1) is intact" in str(e.value)
    assert "\n" not in str(e.value)
    # the start and generation 1
    assert checkpoint.checkpoints(d) == [0, 1] and logged_generations(d) == 1
    with np.load(checkpoint.npz_path(d, 1)) as ckpt:
        assert np.isfinite(ckpt["theta"]).all()
    assert runlog.read_json(d / runlog.STATUS_FILE)["state"] == "failed"


COMMITTED = sorted((ROOT / "runs").glob("**/.hydra/config.yaml"))


@pytest.mark.skipif(not COMMITTED, reason="no committed runs")
def test_every_committed_run_loads_as_a_typed_config_and_its_log_resumes(tmp_path):
    """Old run directories are migrated on load (keys added or removed since), not refused."""
    for config_path in COMMITTED:
        run_dir = config_path.parent.parent
        config = load_run_config(run_dir)
        assert config.game
        if kind_name(config) == "atari":  # a MuJoCo run (Table 1) has no pair starts
            assert config.es.pair_starts in ("independent", "shared")
    old = next(p.parent.parent for p in COMMITTED if (p.parent.parent / "progress.csv").exists())
    copy = tmp_path / runlog.PROGRESS_FILE
    copy.write_bytes((old / runlog.PROGRESS_FILE).read_bytes())
    logged = len(pd.read_csv(copy))
    progress = runlog.ProgressLog(copy)
    progress.load(keep_below=logged)  # an older schema's rows are kept, as text
    before = pd.read_csv(old / runlog.PROGRESS_FILE, dtype=str)
    progress.append(dict(progress.rows[-1], generation=logged))
    after = pd.read_csv(copy, dtype=str)
    assert list(after.columns) == list(runlog.PROGRESS_COLUMNS)
    kept = [c for c in before.columns if c in runlog.PROGRESS_COLUMNS]
    pd.testing.assert_frame_equal(after.iloc[:logged][kept], before[kept])


def test_old_config_keys_are_migrated(tmp_path):
    from omegaconf import OmegaConf

    cfg = OmegaConf.to_container(make_config(*BASE), resolve=True)
    del cfg["es"]["pair_starts"], cfg["evaluate"]
    cfg["backend"] = {"name": "pool", "workers": None, "address": None}  # the oldest runs'
    (tmp_path / ".hydra").mkdir()
    (tmp_path / ".hydra" / "config.yaml").write_text(OmegaConf.to_yaml(cfg))
    config = load_run_config(tmp_path, ["evaluate.episodes=3"])
    assert config.es.pair_starts == "independent" and config.evaluate.episodes == 3
    assert config.backend.address is None and config.backend.max_failures_per_generation == 3
    assert config.backend.deadline_s is None  # the deadlines came later: today's defaults
    assert config.backend.deadline_first_s == Deadline().first


def test_a_run_directory_is_named_in_one_place():
    """File names of the run directory live in runlog (a kind's own file in its files.py); no
    other module spells them."""
    names = [
        runlog.PROGRESS_FILE,
        runlog.STATUS_FILE,
        runlog.EVAL_FILE,
        runlog.FINAL_THETA_FILE,
        atari_files.REFERENCE_BATCH_FILE,
    ]
    for path in (ROOT / "es_atari").rglob("*.py"):
        if path.name in ("runlog.py", "files.py"):
            continue
        text = path.read_text()
        for name in names:
            assert f'"{name}"' not in text, f"{path.name} spells {name}"


def test_thread_pinning_and_noop_draws_are_defined_once():
    sources = {p: p.read_text() for p in Path(ROOT).glob("[ae]*/**/*.py")}
    pinning = [str(p.relative_to(ROOT)) for p, t in sources.items() if "OMP_NUM_THREADS" in t]
    assert pinning == ["es_atari/core/threads.py"]
    draws = [str(p.relative_to(ROOT)) for p, t in sources.items() if "noop_max + 1" in t]
    assert draws == ["es_atari/atari/env.py"]
