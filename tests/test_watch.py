"""Watching and scoring any checkpoint, progress lines, sweep status."""

from __future__ import annotations

import hashlib
import json
import signal
import subprocess
import time
from pathlib import Path

import cv2
import pandas as pd
import pytest

from es_atari import sweep
from es_atari.core import checkpoint, progress, runlog
from es_atari.core.evaluation import CHECKPOINT_EVAL_FILE, EvaluationError, evaluate_run
from es_atari.core.runlog import logged_generations

from .conftest import ROOT, command, python_m

VIDEO_STEPS = 30


def digest(run_dir: Path) -> dict[str, str]:
    """Every file of a run directory, by its bytes."""
    return {
        str(p.relative_to(run_dir)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(run_dir.rglob("*"))
        if p.is_file()
    }


def decoded_frames(path: Path) -> int:
    capture = cv2.VideoCapture(str(path))
    n = 0
    while capture.read()[0]:
        n += 1
    capture.release()
    return n


def evaluate(*args: str) -> subprocess.CompletedProcess:
    # one episode in this process: the test is about what is read and written, not the protocol
    quick = ("evaluate.episodes=1", "evaluate.workers=1")
    return python_m("es_atari.evaluate", *args, *quick, timeout=600)


@pytest.mark.slow
def test_checkpoints_of_a_run_in_training_and_of_a_stopped_run_are_watched_from_outside(tmp_path):
    d = tmp_path / "run"
    proc = subprocess.Popen(
        command(d, "budget.generations=40", "checkpoint.keep=50"),
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.time() + 300
        while logged_generations(d) < 2 and proc.poll() is None and time.time() < deadline:
            time.sleep(0.1)
        assert proc.poll() is None, "the run ended before it could be watched"
        # while it trains: generation 1's checkpoint, with its videos
        video = ("evaluate.video=true", f"evaluate.video_max_steps={VIDEO_STEPS}")
        out = evaluate(str(d), "evaluate.checkpoint=1", *video)
        assert out.returncode == 0, out.stderr
        assert proc.poll() is None  # it trained on throughout
        where = tmp_path / "run.eval" / "ckpt-000001"
        assert str(where / CHECKPOINT_EVAL_FILE) in out.stdout
        report = json.loads((where / CHECKPOINT_EVAL_FILE).read_text())
        assert report["checkpoint"] == 1 and report["theta"] == "checkpoints/ckpt-000001.npz"
        logged = pd.read_csv(d / runlog.PROGRESS_FILE)
        assert report["theta_sha256"] == logged["theta_sha256"].iloc[0]  # after generation 0
        assert report["training_frames"] == int(logged["frames"].iloc[0])
        assert min(report["episode_steps"][0], VIDEO_STEPS) == VIDEO_STEPS
        assert decoded_frames(where / "episode0.mp4") == VIDEO_STEPS
        from PIL import Image

        with Image.open(where / "episode0.gif") as gif:
            assert 1 <= gif.n_frames <= VIDEO_STEPS
        assert not (d / runlog.EVAL_FILE).exists() and not list(d.glob("*.mp4"))
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=600)
    assert runlog.read_json(d / runlog.STATUS_FILE)["state"] == "interrupted"

    # a run stopped mid-way: its newest checkpoint; its directory is left byte for byte (in
    # this process from here: one episode, serial, no interpreter to start)
    before = digest(d)
    newest = checkpoint.checkpoints(d)[-1]
    quick = ["evaluate.episodes=1", "evaluate.workers=1"]
    report = evaluate_run(d, quick)
    assert digest(d) == before
    first = tmp_path / "run.eval" / f"ckpt-{newest:06d}" / CHECKPOINT_EVAL_FILE
    assert report["path"] == str(first) and report["checkpoint"] == newest
    kept = first.read_bytes()
    evaluate_run(d, quick)  # again: a new directory, the first result kept
    assert first.read_bytes() == kept
    assert (tmp_path / "run.eval" / f"ckpt-{newest:06d}-2" / CHECKPOINT_EVAL_FILE).exists()
    assert digest(d) == before
    with pytest.raises(EvaluationError, match=r"evaluate.checkpoint='999' is invalid; valid: la"):
        evaluate_run(d, ["evaluate.checkpoint=999"])


def test_budget_share_and_eta():
    frames = progress.Budget(frames=100_000_000)
    left = progress.remaining(10, 25_000_000, 1_000.0, frames)
    assert (left.unit, left.fraction) == ("frames", 0.25)
    assert left.seconds == pytest.approx(3_000.0)
    line = progress.budget_line(10, 25_000_000, 1_000.0, frames)
    assert line == "25.0% of 100M frames, ETA 50m00s"
    gens = progress.Budget(frames=10**9, generations=4)
    assert progress.budget_line(1, 5_000, 3.0, gens) == "25.0% of 4 generations, ETA 9s"
    assert progress.remaining(0, 0, 0.0, gens).seconds is None
    assert progress.evaluation_line(4, 10, 8_000, 20.0) == (
        "eval 4/10 episodes (40%), 8,000 frames in 20s, ETA 30s"
    )


def _fake_job(d: Path, state: str, generations: int, frames_per_gen: int, s_per_gen: float):
    d.mkdir(parents=True)
    runlog.write_json(
        d / runlog.STATUS_FILE,
        {
            "state": state,
            "generation": generations - 1,
            "frames": generations * frames_per_gen,
            "updated": time.time(),
        },
    )
    log = runlog.ProgressLog(d / runlog.PROGRESS_FILE)
    for g in range(generations):
        row = dict.fromkeys(runlog.PROGRESS_COLUMNS, 0)
        row.update(generation=g, frames=(g + 1) * frames_per_gen, wall_s=(g + 1) * s_per_gen)
        log.append(row)


def test_sweep_status_of_a_directory_counts_jobs_and_the_time_left(tmp_path):
    root = tmp_path / "runs" / "sweeps" / "quick" / "smoke"  # +sweep=quick budget=smoke
    _fake_job(root / "Pong" / "seed=0", "finished", 3, 5_000, 10.0)
    _fake_job(root / "Boxing" / "seed=0", "running", 1, 5_000, 10.0)
    _fake_job(root / "Freeway" / "seed=0", "failed", 2, 5_000, 10.0)
    out = python_m("es_atari.sweep", "status", str(root))
    assert out.returncode == 0, out.stderr
    assert "5 jobs: done 1, failed 1, missing 2, running 1" in out.stdout
    # smoke: 3 generations at 10 s each: Boxing 2 left, Freeway 1, Kangaroo and Atlantis 3
    assert "rest: 4 jobs, 1m30s of training" in out.stdout
    # the same jobs from the multirun.yaml Hydra writes, wherever the directory is
    moved = tmp_path / "elsewhere"
    root.rename(moved)
    (moved / "multirun.yaml").write_text(
        "hydra:\n  overrides:\n    task: ['+sweep=quick', budget=smoke, game=Pong]\n"
    )
    found = sweep.jobs(sweep.overrides_of(moved), moved)
    assert [j.run_dir for j in found] == [moved / "Pong" / "seed=0"]
    assert "1 jobs: done 1" in python_m("es_atari.sweep", "status", str(moved)).stdout
    bad = python_m("es_atari.sweep", "status", str(tmp_path))
    assert bad.returncode == 2 and "valid sweeps: all_games" in bad.stderr
