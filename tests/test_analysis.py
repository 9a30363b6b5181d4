"""The analysis stage on run directories written by the real run-log writer."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from omegaconf import OmegaConf

from analysis import aggregates, reference, tables
from analysis.runs import load_runs
from es_atari.core import runlog

from .conftest import ROOT, make_config, python_m


def fake_run(
    root: Path,
    game: str,
    seed: int,
    budget: str,
    state: str,
    evals: list[float],
    eval_json: float | None,
    table2: bool = True,
) -> Path:
    """A run directory written with es_atari.core.runlog, as training writes it."""
    d = root / budget / game.replace(" ", "") / f"seed={seed}"
    cfg = make_config(f"game={game}", f"seed={seed}", f"budget={budget}")
    runlog.write_text(d / ".hydra" / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
    progress = runlog.ProgressLog(d / runlog.PROGRESS_FILE)
    for g, e in enumerate(evals):
        row = dict.fromkeys(runlog.PROGRESS_COLUMNS, 0)
        row.update(
            generation=g,
            frames=(g + 1) * 1_000_000,
            wall_s=(g + 1) * 60.0,
            eval_return_mean=e,
            pop_return_mean=e - 1.0,
            theta_sha256="0" * 64,
        )
        progress.append(row)
    runlog.write_json(
        d / runlog.STATUS_FILE,
        {
            "state": state,
            "generation": len(evals) - 1,
            "frames": len(evals) * 1_000_000,
            "updated": time.time(),
        },
    )
    runlog.write_json(d / runlog.RUN_FILE, {"versions": {"numpy": np.__version__}})
    if eval_json is not None:
        runlog.write_json(
            d / "eval.json",
            {
                "mean": eval_json,
                "std": 1.0,
                "scores": [eval_json] * 10,
                "protocol": {
                    "table2": table2,
                    "episodes": 10,
                    "noop_max": 30,
                    "max_frames": 108000,
                },
            },
        )
    return d


@pytest.fixture(scope="module")
def run_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("runs")
    fake_run(root, "Pong", 0, "local", "finished", [-20, -15, -8], 5.0)
    fake_run(root, "Pong", 1, "local", "finished", [-20, -12, -2], 7.0)
    fake_run(root, "Pong", 0, "smoke", "finished", [-21], -21.0, table2=False)  # smaller budget
    fake_run(root, "Breakout", 0, "local", "running", [1.0, 2.0, 3.0], None)
    fake_run(root, "Q*Bert", 0, "local", "failed", [100.0], None)
    return root


@pytest.fixture(scope="module")
def report(run_root, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("report")
    done = python_m("analysis", str(run_root), "--out", str(out), "--reps", "500")
    assert done.returncode == 0, done.stderr
    return out


def test_discovers_runs_from_their_configs(run_root):
    runs = load_runs([run_root])
    found = sorted((r.game, r.seed, r.budget, r.state) for r in runs)
    assert found == [
        ("Breakout", 0, "local", "running"),
        ("Pong", 0, "local", "finished"),
        ("Pong", 0, "smoke", "finished"),
        ("Pong", 1, "local", "finished"),
        ("Q*Bert", 0, "local", "failed"),
    ]


def test_a_resumed_run_is_read_with_the_config_it_ended_under(tmp_path):
    d = fake_run(tmp_path, "Pong", 3, "local", "finished", [-20.0], None)
    ended = make_config("game=Pong", "seed=3", "budget=local", "budget.name=tuning")
    for stamp, cfg in (("20261212-101500", ended), ("20261212-093000", make_config("game=Pong"))):
        runlog.write_text(d / ".hydra" / f"resumed-{stamp}.yaml", OmegaConf.to_yaml(cfg))
    (run,) = load_runs([tmp_path])
    assert (run.budget, run.seed) == ("tuning", 3)


def test_table2_values(report):
    table = pd.read_csv(report / "table2.csv").set_index("game")
    assert len(table) == 50
    pong = table.loc["Pong"]
    assert pong["ours_local"] == 6.0 and pong["ours_local_seeds"] == 2  # the local runs
    assert "ours_smoke" not in table.columns  # a pipeline check: no column of ours
    assert pong["ours_local_std"] == pytest.approx(np.std([5.0, 7.0], ddof=1))
    assert pong["ours_local_from_eval"]
    breakout = table.loc["Breakout"]
    assert breakout["ours_local"] == 3.0 and not breakout["ours_local_from_eval"]  # logged
    assert table.loc["Q*Bert", "ours_local"] == 100.0
    assert pd.isna(table.loc["Amidar", "ours_local"])  # not run: blank
    assert table.loc["Pong", "es_ff_1hour"] == 21.0 and table.loc["Enduro", "a3c_ff_1day"] < 0
    assert table.loc["Pong", "best_paper"] == "es_ff_1hour"
    assert table.loc["Enduro", "best_paper"] == "dqn"  # signed: A3C's -82.2 is not the best
    md = (report / "table2.md").read_text()
    assert "| 6.0 ± 1.4 | 2 | 3.0M |" in md and "3.0*" in md and "Enduro †" in md
    assert "**21.0**" in md
    tex = (report / "table2.tex").read_text()
    assert tex.startswith("\\begin{tabular}") and "6.0 $\\pm$ 1.4" in tex


def test_paper_es_against_a3c_is_22_better_28_worse(report):
    table = tables.table2([])
    row = tables.win_loss(table, "es_ff_1hour").set_index("versus").loc["A3C FF, 1 day"]
    assert (row["better"], row["worse"], row["games"]) == (22, 28, 50)
    assert "| A3C FF, 1 day | 50 | 22 | 28 | 0 |" in (report / "README.md").read_text()


def test_human_normalised_arithmetic(report):
    norm = pd.read_csv(report / "human_normalised.csv").set_index("game")
    noop = pd.read_csv(ROOT / "analysis/reference/random_human_noop.csv").set_index("game")
    starts = pd.read_csv(ROOT / "analysis/reference/random_human_human_starts.csv").set_index(
        "game"
    )
    r, h = noop.loc["Pong", "random"], noop.loc["Pong", "human"]
    assert norm.loc["Pong", "ours_local"] == pytest.approx((6.0 - r) / (h - r))
    assert norm.loc["Pong", "es_ff_1hour"] == pytest.approx((21.0 - r) / (h - r))
    rs, hs = starts.loc["Pong", "random"], starts.loc["Pong", "human"]
    assert norm.loc["Pong", "dqn"] == pytest.approx((16.2 - rs) / (hs - rs))  # human starts
    assert reference.normalise(h, "Pong", "noop") == pytest.approx(1.0)


def test_aggregates_count_results_only(run_root):
    aggregate = aggregates.aggregate_with_ci(load_runs([run_root]), reps=500)
    assert list(aggregate) == ["local"]  # the smoke run is a pipeline check
    agg = aggregate["local"]
    # Breakout (running) and Q*Bert (failed) have provisional scores only: not counted
    assert agg["games"] == ["Pong"] and agg["runs_per_game"] == {"Pong": 2}
    assert agg["interval"] is None and agg["mean"]["ci95"] is None  # one game: no interval
    assert agg["mean"]["value"] == pytest.approx(reference.normalise(6.0, "Pong", "noop"))
    assert agg["median"]["value"] == agg["mean"]["value"]


def test_figures_and_report_page(report):
    figures = report / "figures"
    for stem in ("curves_pong", "curves_breakout", "grid_frames", "grid_hours"):
        png, svg = figures / f"{stem}.png", figures / f"{stem}.svg"
        assert png.stat().st_size > 10_000
        assert "<svg" in svg.read_text()[:500]
    assert "Pong (local budget)" in (figures / "curves_pong.svg").read_text()
    # every Pong run, the smoke one beside the two local ones; Breakout has one run: no figure
    every = (figures / "runs_pong.svg").read_text()
    assert all(f"{b}, seed {s}" in every for b, s in (("local", 0), ("local", 1), ("smoke", 0)))
    assert not (figures / "runs_breakout.png").exists()
    page = (report / "README.md").read_text()
    for needle in (
        "## Table 2, reproduced",
        "figures/grid_frames.png",
        "figures/runs_pong.png",
        "running",
        "failed",
        "python -m analysis",
        "## Protocol, budgets and versions",
        "of 3.0M training frames at most",  # the longest fake run: 3 generations of 1M frames
    ):
        assert needle in page


def test_bad_paths_are_refused_in_one_line(tmp_path):
    done = python_m("analysis", str(tmp_path / "nope"), "--out", str(tmp_path / "out"))
    assert done.returncode == 2 and "no such path" in done.stderr
    assert "Traceback" not in done.stderr
