"""Checkpoints, resume, signals, damage and the Table 2 evaluation."""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import subprocess
import time
from pathlib import Path

import numpy as np
import pandas as pd
import psutil
import pytest

from es_atari.core import checkpoint, runlog
from es_atari.core.runlog import logged_generations

from .conftest import (
    BASE,
    PYTHON,
    ROOT,
    command,
    made_once,
    make_config,
    pool_worker_pids,
    python_m,
    run_cli,
    shas,
)


def start(run_dir: Path, *extra: str, env: dict[str, str] | None = None) -> subprocess.Popen:
    """The 6-generation run in the background, its output captured."""
    return subprocess.Popen(
        command(run_dir, "budget.generations=6", *extra),
        cwd=ROOT,
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=None if env is None else {**os.environ, **env},
    )


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    """An uninterrupted run of 6 generations, once for all of the session's workers."""

    def run(d: Path) -> None:
        out = run_cli(d / "run", "budget.generations=6")
        assert out.returncode == 0, out.stderr

    return made_once(tmp_path_factory, "resume-reference", run) / "run"


@pytest.mark.slow
def test_sigkill_at_random_points_then_resume_is_bit_identical(tmp_path, reference):
    d = tmp_path / "run"
    rng = np.random.default_rng(7)
    kills = 0
    for _ in range(12):
        proc = subprocess.Popen(
            command(d, "budget.generations=6"),
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        before = logged_generations(d)
        deadline = time.time() + 120
        while proc.poll() is None and logged_generations(d) <= before and time.time() < deadline:
            time.sleep(0.05)  # wait for one more generation, then kill somewhere in the next
        time.sleep(float(rng.uniform(0.0, 1.2)))
        if proc.poll() is None:
            proc.kill()  # SIGKILL: no handler runs, files may be mid-write
            proc.wait()
            kills += 1
        if runlog.read_json(d / runlog.STATUS_FILE).get("state") == "finished":
            break
    else:
        pytest.fail("the run never finished")
    assert kills >= 2
    assert shas(d) == shas(reference)
    np.testing.assert_array_equal(
        np.load(d / runlog.FINAL_THETA_FILE), np.load(reference / runlog.FINAL_THETA_FILE)
    )


@pytest.mark.slow
def test_a_run_killed_before_its_first_due_checkpoint_is_continued(tmp_path, reference):
    """A job preempted early (checkpoint.every not yet reached) continues from its start."""
    d = tmp_path / "run"
    proc = start(d, "checkpoint.every=100")
    deadline = time.time() + 120
    while proc.poll() is None and logged_generations(d) < 2 and time.time() < deadline:
        time.sleep(0.05)
    proc.kill()  # SIGKILL: no exit checkpoint
    proc.wait()
    assert logged_generations(d) >= 1 and checkpoint.checkpoints(d) == [0]
    out = run_cli(d, "budget.generations=6", "checkpoint.every=100")
    assert out.returncode == 0, out.stderr
    assert "resuming" in out.stdout + out.stderr
    assert shas(d) == shas(reference)


@pytest.mark.slow
def test_a_run_started_by_make_says_once_to_continue_with_make(tmp_path):
    d = tmp_path / "run"
    again = "make reproduce GAME=Pong BUDGET=smoke SEED=0 BACKEND=pool"
    proc = start(d, env={"ES_ATARI_CONTINUE": again})  # as the Makefile's reproduce sets it
    while logged_generations(d) < 1 and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 130
    assert (out + err).count("Continue with") == 1 and f"Continue with: {again}\n" in err


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_at_a_clean_point_and_resume_matches(tmp_path, reference, signum):
    d = tmp_path / "run"
    proc = start(d)
    while logged_generations(d) < 1 and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signum
    assert f"Continue with: {PYTHON} -m es_atari" in err and f"hydra.run.dir={d}" in err
    assert "Traceback" not in err
    status = runlog.read_json(d / runlog.STATUS_FILE)
    assert status["state"] == "interrupted"
    # a checkpoint of the last generation
    assert checkpoint.checkpoints(d)[-1] == logged_generations(d)
    assert logged_generations(d) < 6
    out = run_cli(d, "budget.generations=6")
    assert out.returncode == 0, out.stderr
    assert shas(d) == shas(reference)


@pytest.mark.slow
def test_second_sigint_stops_at_once_keeping_the_last_checkpoint(tmp_path, reference):
    d = tmp_path / "run"
    proc = start(d)
    # Generation 2 under way: its predecessor's checkpoint is written (a first Ctrl-C before
    # it would stop cleanly there, with nothing left for the second to cut short).
    while not (d / runlog.CHECKPOINT_DIR / "ckpt-000002.json").exists() and proc.poll() is None:
        time.sleep(0.05)
    time.sleep(0.3)
    proc.send_signal(signal.SIGINT)
    time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    while proc.poll() is None:  # and more Ctrl-C while it exits: no traceback
        time.sleep(0.1)
        with contextlib.suppress(ProcessLookupError):
            proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "stopped at once" in err and "Traceback" not in err, err
    assert runlog.read_json(d / runlog.STATUS_FILE)["state"] == "interrupted"
    out = run_cli(d, "budget.generations=6")
    assert out.returncode == 0, out.stderr
    assert shas(d) == shas(reference)


def _kill_a_worker_in_generation_2(run_dir: Path, *extra: str) -> tuple[subprocess.Popen, int]:
    proc = subprocess.Popen(
        command(run_dir, "budget.generations=4", "backend.workers=2", *extra),
        cwd=ROOT,
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    deadline = time.time() + 120
    while logged_generations(run_dir) < 2 and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    time.sleep(0.3)  # generation 2 is under way (the checkpoint of 1 is written)
    workers = pool_worker_pids(proc.pid)
    assert len(workers) == 2 and proc.poll() is None
    psutil.Process(workers[1]).send_signal(signal.SIGKILL)
    return proc, workers[1]


@pytest.mark.slow
def test_worker_killed_mid_generation_is_replaced_and_the_run_is_bit_identical(tmp_path, reference):
    d = tmp_path / "run"
    proc, victim = _kill_a_worker_in_generation_2(d)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    (line,) = [x for x in (out + err).splitlines() if f"(pid {victim}) died with" in x]
    # 1 task if it died playing one, 0 if between two (then found out when dealt the next)
    assert re.search(r"-9 \(SIGKILL\); [01] task\(s\) dealt again; worker 1 \(pid ", line)
    assert shas(d) == shas(reference)[:4]  # as if nothing had died
    failures = pd.read_csv(d / runlog.PROGRESS_FILE)["worker_failures"]
    assert failures.sum() == 1 and failures.iloc[2:4].sum() == 1, failures.tolist()
    assert runlog.read_json(d / runlog.STATUS_FILE)["state"] == "finished"


@pytest.mark.slow
def test_with_no_failures_allowed_a_killed_worker_stops_in_one_line_and_resume_is_bit_identical(
    tmp_path, reference
):
    d = tmp_path / "run"
    proc, victim = _kill_a_worker_in_generation_2(d, "backend.max_failures_per_generation=0")
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 1 and "Traceback" not in err
    (line,) = [x for x in err.splitlines() if x.startswith("error:")]
    assert f"(pid {victim}) died with exit status -9 (SIGKILL)" in line
    assert "the last checkpoint (generation " in line and f"hydra.run.dir={d}" in line
    status = runlog.read_json(d / runlog.STATUS_FILE)
    assert status["state"] == "failed" and "died" in status["error"]
    latest = checkpoint.latest_valid(d)
    assert latest is not None and latest["generation"] == logged_generations(d) >= 2
    out = run_cli(d, "budget.generations=4", "backend.workers=2")
    assert out.returncode == 0, out.stderr
    assert shas(d) == shas(reference)[:4]


@pytest.mark.slow
def test_damaged_checkpoint_is_skipped_for_the_previous_one(tmp_path, reference):
    d = tmp_path / "run"
    assert run_cli(d, "budget.generations=4").returncode == 0
    newest = checkpoint.npz_path(d, checkpoint.checkpoints(d)[-1])
    data = newest.read_bytes()
    newest.write_bytes(data[: len(data) // 2])  # truncated, as by a crash or a full disk
    out = run_cli(d, "budget.generations=6")  # a larger budget extends the finished run
    assert out.returncode == 0, out.stderr
    assert "checkpoint 4 is damaged" in out.stdout + out.stderr
    assert "from generation 3" in out.stdout + out.stderr
    assert shas(d) == shas(reference)


def test_resume_refuses_a_changed_config_and_names_the_keys(tmp_path, reference):
    d = tmp_path / "run"
    assert run_cli(d, "budget.generations=2").returncode == 0
    before = (d / runlog.PROGRESS_FILE).read_text()
    out = run_cli(d, "budget.generations=3", "es.sigma=0.01", "es.l2=0.001")
    assert out.returncode == 2
    assert "es.sigma: 0.02 -> 0.01" in out.stderr and "es.l2: 0.005 -> 0.001" in out.stderr
    assert (d / runlog.PROGRESS_FILE).read_text() == before
    # keys that cannot change results (the worker count) are allowed
    out = run_cli(d, "budget.generations=3", "backend.workers=2")
    assert out.returncode == 0, out.stderr
    assert shas(d) == shas(reference)[:3]
    # a finished run is not retrained
    out = run_cli(d, "budget.generations=3")
    assert out.returncode == 0 and "not retrained" in out.stdout + out.stderr
    assert shas(d) == shas(reference)[:3]


def test_a_run_copied_without_its_checkpoints_is_never_restarted_over_its_log(tmp_path, reference):
    """As a committed run arrives in a fresh clone: logs and config, no parameters."""
    d = tmp_path / "run"
    shutil.copytree(reference, d, ignore=shutil.ignore_patterns("checkpoints", "*.npy", "*.npz"))
    before = (d / runlog.PROGRESS_FILE).read_text()
    out = run_cli(d, "budget.generations=6")  # finished under this budget: nothing to do
    assert out.returncode == 0 and "not retrained" in out.stdout + out.stderr
    out = run_cli(d, "budget.generations=7")  # more: only a checkpoint could continue it
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert "has 6 logged generations but no valid checkpoint" in out.stderr
    assert (d / runlog.PROGRESS_FILE).read_text() == before
    assert not (d / runlog.CHECKPOINT_DIR).exists()


@pytest.mark.slow
def test_a_second_process_on_the_same_run_directory_is_refused(tmp_path):
    d = tmp_path / "run"
    first = start(d)
    while logged_generations(d) < 1 and first.poll() is None:
        time.sleep(0.05)
    second = run_cli(d, "budget.generations=6")
    assert second.returncode == 2 and "Traceback" not in second.stderr
    assert f"in use by another training process (pid {first.pid})" in second.stderr
    first.communicate(timeout=180)
    assert first.returncode == 0 and logged_generations(d) == 6  # the first run was not disturbed


def test_unwritable_run_directory_is_reported_before_training(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a directory")
    out = run_cli(blocker / "run")
    assert out.returncode == 2 and "is not writable" in out.stderr
    assert "Traceback" not in out.stderr


def test_full_disk_is_reported_before_training(tmp_path, monkeypatch):
    from es_atari.core import rundir
    from es_atari.core.loop import train

    monkeypatch.setattr(
        rundir.shutil, "disk_usage", lambda _: type("Usage", (), {"free": 1 << 20})()
    )
    with pytest.raises(runlog.RunDirError, match="MB free; its checkpoints need"):
        train(make_config(*BASE), tmp_path / "run")
    assert not (tmp_path / "run" / runlog.PROGRESS_FILE).exists()


@pytest.mark.slow
def test_evaluation_protocol(tmp_path):
    """No-ops within 1..30, the frame cap respected, raw scores: replayed episode by episode."""
    from es_atari.atari.replica import make_eval_env, run_policy
    from es_atari.atari.rollout import run_episode
    from es_atari.core.evaluation import evaluate_run

    d = tmp_path / "run"
    out = run_cli(d, "game=SpaceInvaders", "budget.generations=1")
    assert out.returncode == 0, out.stderr
    report = evaluate_run(
        d,
        [
            "evaluate.episodes=4",
            "evaluate.max_frames=3000",
            "evaluate.workers=2",
            "evaluate.video=true",
            "evaluate.video_max_steps=20",
        ],
    )
    saved = runlog.read_json(d / "eval.json")
    assert saved["scores"] == report["scores"] and len(saved["scores"]) == 4
    assert all(1 <= n <= 30 for n in saved["noops"])
    assert all(f <= 3000 for f in saved["episode_frames"])
    assert saved["frames"] == sum(saved["episode_frames"])
    assert saved["mean"] == pytest.approx(np.mean(saved["scores"]))
    assert saved["std"] == pytest.approx(np.std(saved["scores"], ddof=1))
    assert max(saved["scores"]) > 1  # Space Invaders scores 5..30 per alien: not clipped
    assert saved["protocol"]["max_frames"] == 3000 and not saved["protocol"]["table2"]
    # the same episodes replayed here, by hand
    cfg = make_config(*BASE, "game=SpaceInvaders", "evaluate.max_frames=3000")
    from omegaconf import OmegaConf

    config = OmegaConf.to_object(cfg)
    env = make_eval_env(config, "ALE/SpaceInvaders-v5")
    assert env.prep.max_episode_frames == 3000 and env.prep.noop_max >= 30
    policy = run_policy(config, env.n_actions, d)
    theta = np.load(d / runlog.FINAL_THETA_FILE)
    for score, noops, frames in zip(
        saved["scores"], saved["noops"], saved["episode_frames"], strict=True
    ):
        episode = run_episode(env, policy.freeze(theta), noops, step_cap=10**9)
        assert (episode.episode_return, episode.frames) == (score, frames)
    from PIL import Image

    with Image.open(d / "eval_episode0.gif") as gif:
        # Pillow merges identical consecutive images into one longer one: count play time
        durations = []
        for i in range(gif.n_frames):
            gif.seek(i)
            durations.append(gif.info["duration"])
        assert 2 <= gif.n_frames <= 20 and sum(durations) == pytest.approx(20 * 67, abs=67)
    # evaluating again keeps the earlier evaluation, byte for byte, under evaluations/
    first = (d / "eval.json").read_bytes()
    evaluate_run(d, ["evaluate.episodes=2", "evaluate.max_frames=1000"])
    frames = saved["training_frames"]
    assert (d / "evaluations" / f"eval-{frames}.json").read_bytes() == first
    assert runlog.read_json(d / "eval.json")["protocol"]["episodes"] == 2


def test_evaluate_cli_refuses_unknown_keys_and_unfinished_runs(tmp_path):
    out = python_m("es_atari.evaluate", str(tmp_path))
    assert out.returncode == 2 and "not a run directory" in out.stderr
    (tmp_path / ".hydra").mkdir()
    (tmp_path / ".hydra" / "config.yaml").write_text("game: Pong\n")
    out = python_m("es_atari.evaluate", str(tmp_path))
    assert out.returncode == 2 and "has not finished training" in out.stderr
    assert "Traceback" not in out.stderr
    os.remove(tmp_path / ".hydra" / "config.yaml")
