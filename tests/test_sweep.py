"""Sweeps: composition without running, and a 2-game sweep run twice."""

from __future__ import annotations

import subprocess
import sys

import pandas as pd
import pytest

from es_atari import sweep
from es_atari.atari.games import all_games, resolve_game
from es_atari.sweep import job_state, jobs

from .conftest import ROOT, python_m


def games_of(found):
    return [next(o.split("=", 1)[1] for o in j.overrides if o.startswith("game=")) for j in found]


def test_all_games_sweep_is_the_50_games_of_table2():
    found = jobs(["+sweep=all_games", "seed=0"])
    assert len(found) == 50
    assert [resolve_game(g).ale_id for g in games_of(found)] == [g.ale_id for g in all_games()]
    assert all(str(j.run_dir).startswith("runs/sweeps/all_games/local/") for j in found)
    assert str(found[32].run_dir) == "runs/sweeps/all_games/local/Qbert/seed=0"
    assert len(jobs(["+sweep=all_games"])) == 150  # the default seeds 0, 1, 2


def test_sweep_overrides_compose_as_hydra_users_expect():
    subset = jobs(["+sweep=all_games", "game=Pong,Breakout", "budget=smoke"])
    assert [j.overrides for j in subset] == [
        ("game=Pong", "seed=0"),
        ("game=Pong", "seed=1"),
        ("game=Pong", "seed=2"),
        ("game=Breakout", "seed=0"),
        ("game=Breakout", "seed=1"),
        ("game=Breakout", "seed=2"),
    ]
    assert str(subset[0].run_dir) == "runs/sweeps/all_games/smoke/Pong/seed=0"
    assert len(jobs(["+sweep=all_games", "seed=0,1,2,3"])) == 200
    quick = jobs(["+sweep=quick"])
    assert games_of(quick) == ["Pong", "Boxing", "Freeway", "Kangaroo", "Atlantis"]
    seeds = jobs(["+sweep=seeds", "game=Breakout"])
    assert [str(j.run_dir) for j in seeds] == [
        f"runs/sweeps/seeds/local/Breakout/seed={s}" for s in range(5)
    ]


@pytest.mark.parametrize(
    "overrides",
    [
        ["+sweep=mujoco_table1"],  # budget.frames read per task from the budget's table
        ["+sweep=all_games", "game=Pong,Breakout", "budget=smoke,survey", "seed=0,1"],
        ["+sweep=quick", "+launcher=parallel", "budget.frames=5000"],
    ],
)
def test_jobs_that_share_one_compose_are_the_jobs_of_a_compose_each(overrides, monkeypatch):
    shared = jobs(overrides)

    def compose_each(fixed, job, _shared):
        return sweep.hydra_compose(
            config_name="config", overrides=fixed + job, return_hydra_config=True
        )

    monkeypatch.setattr(sweep, "_job_config", compose_each)
    assert shared == jobs(overrides)


def test_slurm_launcher_config_composes():
    out = python_m("es_atari", "+sweep=quick", "+launcher=slurm", "--cfg", "hydra")
    assert out.returncode == 0, out.stderr
    assert "submitit_slurm" in out.stdout or "SlurmLauncher" in out.stdout


@pytest.mark.slow
def test_two_game_smoke_sweep_runs_and_relaunch_retrains_nothing(tmp_path):
    sweep = ["+sweep=quick", "budget=smoke", "game=Pong,Breakout", f"hydra.sweep.dir={tmp_path}"]
    first = python_m("es_atari", *sweep, timeout=300)
    assert first.returncode == 0, first.stderr
    found = jobs(sweep)
    assert [j.run_dir for j in found] == [tmp_path / "Pong/seed=0", tmp_path / "Breakout/seed=0"]
    assert [job_state(j.run_dir)["state"] for j in found] == ["done", "done"]
    before = {j.run_dir: (j.run_dir / "progress.csv").read_bytes() for j in found}
    stamps = {j.run_dir: (j.run_dir / "progress.csv").stat().st_mtime_ns for j in found}
    again = python_m("es_atari", *sweep, timeout=300)
    assert again.returncode == 0, again.stderr
    assert (again.stdout + again.stderr).count("not retrained") == 2
    for j in found:
        assert (j.run_dir / "progress.csv").read_bytes() == before[j.run_dir]
        assert (j.run_dir / "progress.csv").stat().st_mtime_ns == stamps[j.run_dir]
    status = python_m("es_atari.sweep", "status", *sweep)
    assert "2 jobs: done 2" in status.stdout
    # and the report from the sweep's directory
    report = tmp_path / "report"
    done = python_m("analysis", str(tmp_path), "--out", str(report), "--reps", "200")
    assert done.returncode == 0, done.stderr
    # smoke runs are pipeline checks: listed with their state, never scored as results
    runs = pd.read_csv(report / "runs.csv")
    assert sorted(runs["game"]) == ["Breakout", "Pong"]
    assert set(runs["counted as"]) == {"pipeline check"}
    table = pd.read_csv(report / "table2.csv")
    assert not any(c.startswith("ours_smoke") for c in table.columns)


@pytest.mark.slow
def test_a_failing_job_does_not_stop_the_sweep_whose_end_names_it(tmp_path):
    sweep = ["+sweep=quick", "budget=smoke", "game=NoSuchGame,Pong", "budget.generations=1"]
    out = python_m("es_atari", *sweep, "evaluate.at_end=false", f"hydra.sweep.dir={tmp_path}")
    assert out.returncode == 1 and "Traceback" not in out.stderr
    assert "error: unknown game 'NoSuchGame'" in out.stderr  # the job's own error, as it happened
    assert job_state(tmp_path / "Pong/seed=0")["state"] == "done"  # the next job still ran
    last = out.stderr.strip().splitlines()[-1]
    assert last.startswith("error: 1 of 2 jobs did not finish: game=NoSuchGame seed=0 (missing).")
    assert "python -m es_atari.sweep status +sweep=quick" in last


def test_status_lists_missing_jobs(tmp_path):
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "es_atari.sweep",
            "status",
            "+sweep=quick",
            f"hydra.sweep.dir={tmp_path}",
        ],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert out.returncode == 0 and "5 jobs: missing 5" in out.stdout


def test_the_sweep_cli_refuses_a_missing_sweep_and_an_unreadable_override_in_one_line(tmp_path):
    out = python_m("es_atari.sweep", "status", "game=Pong")
    assert out.returncode == 2 and out.stderr.strip() == (
        "error: +sweep=<name> is required; valid: all_games, mujoco_table1, quick, seeds"
    )
    out = python_m("es_atari.sweep", "list", "+sweep=quick", f"hydra.sweep.dir={tmp_path}/a=b")
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.strip().endswith(f"quote its value: 'hydra.sweep.dir=\"{tmp_path}/a=b\"'")
