"""Live curves in TensorBoard: +logging=tensorboard writes every progress.csv row to
event files as it is written; a resumed run shows each generation once."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import pandas as pd
import pytest

from es_atari.core import checkpoint, runlog, tensorboard
from es_atari.core.runlog import logged_generations

from .conftest import ROOT, command

TB = ("+logging=tensorboard", "budget.generations=5", "checkpoint.every=2")


def test_every_numeric_progress_column_has_a_tag():
    numeric = [c for c in runlog.PROGRESS_COLUMNS if c not in tensorboard.NOT_SCALARS]
    assert sorted(tensorboard.COLUMN_TAGS) == sorted(numeric)
    assert len(set(tensorboard.COLUMN_TAGS.values())) == len(numeric)


def test_off_by_default_writes_nothing(tmp_path):
    board = tensorboard.board(tmp_path, 0)
    board.write({"frames": 1})
    assert not (tmp_path / tensorboard.DIR).exists()


def scalars(log_dir: Path) -> dict[str, list[tuple[int, float]]]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(log_dir), size_guidance={"scalars": 0})
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


@pytest.mark.slow
def test_event_files_hold_the_progress_rows_once_across_a_kill_and_resume(tmp_path):
    pytest.importorskip("tensorboard")
    d = tmp_path / "run"
    proc = subprocess.Popen(
        command(d, *TB), cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL
    )
    deadline = time.time() + 180
    while logged_generations(d) < 3 and proc.poll() is None and time.time() < deadline:
        time.sleep(0.05)
    proc.kill()  # after generation 2's row, before its checkpoint (every 2): it is redone
    proc.wait()
    logged = logged_generations(d)
    assert checkpoint.checkpoints(d)[-1] < logged < 5, "killed too late to test the resume"
    before = scalars(d / tensorboard.DIR)["counters/generation"]
    # written as each row was, just before it: a kill between the two leaves one row more here,
    # which the resume purges
    assert [g for _, g in before][:logged] == list(range(logged))
    assert len(before) in (logged, logged + 1)

    out = subprocess.run(command(d, *TB), capture_output=True, text=True, cwd=ROOT, timeout=180)
    assert out.returncode == 0, out.stderr
    assert len(list((d / tensorboard.DIR).glob("events.out.tfevents.*"))) == 2  # one per run
    progress = pd.read_csv(d / runlog.PROGRESS_FILE)
    found = scalars(d / tensorboard.DIR)
    for column, tag in tensorboard.COLUMN_TAGS.items():
        expected = [
            (int(f), float(v))
            for f, v in zip(progress["frames"], progress[column], strict=True)
            if pd.notna(v)
        ]
        got = found[tag]
        # each generation once (the killed run's redone rows purged), steps = frames, and the
        # values progress.csv kept (wall-clock columns differ between the two attempts)
        assert [s for s, _ in got] == [s for s, _ in expected], tag
        assert [v for _, v in got] == pytest.approx([v for _, v in expected], rel=1e-6), tag
