"""Table 1 from learning curves: the paper's tables and the crossing rules, on made-up curves."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis import table1, table1_report
from analysis.runs import Run
from analysis.table1 import Curve, compare, first_reach, levels, mean_curve


def test_paper_tables_are_complete_and_consistent():
    t3, t1 = table1.table3(), table1.table1_paper()
    assert len(t3) == 24 and list(t1["environment"]) == list(table1.TASKS)
    assert list(t3["environment"].unique()) == list(table1.TASKS)
    for r in t3.itertuples():
        # Table 1 is Table 3's last column
        assert t1.set_index("environment").loc[r.environment, f"pct_{r.pct_trpo_progress}"] == (
            r.es_over_trpo
        )
        # ... and the printed ratio matches the rounded timesteps to about 1%
        assert r.es_timesteps / r.trpo_timesteps == pytest.approx(r.es_over_trpo, rel=0.015)
        assert r.trpo_timesteps <= 5e6  # "TRPO's learning progress at 5 million timesteps"


def test_levels_lie_on_a_line_from_trpos_start():
    for task in table1.TASKS:
        lv = levels(task)
        assert sorted(lv) == [25, 50, 75, 100]
        span = (lv[100] - lv[25]) / 0.75
        start = lv[100] - span
        for p in (50, 75):
            # to within 1% of the span (InvertedPendulum 75%: -0.6%; the paper does not say why)
            assert lv[p] == pytest.approx(start + p / 100 * span, abs=0.01 * abs(span))
    assert levels("HalfCheetah-v5")[25] == -1.35  # progress is not measured from 0


def test_curve_that_never_crosses():
    curve = ([0, 1e5, 2e5, 3e5], [10.0, 20.0, 30.0, 40.0])
    assert first_reach(curve, 41.97) is None
    df = compare({"Swimmer": curve})
    assert list(df["pct_trpo_progress"]) == [25, 50, 75, 100]
    assert df["ours_timesteps"].isna().all() and df["ours_over_trpo"].isna().all()
    assert (df["ours"] == "not reached in 3e+05 timesteps").all()
    assert "not reached in 3e+05 timesteps" in table1.to_markdown(df)
    # and why: where the curve ends and its best, below the level
    text = table1.to_markdown(df)
    assert "- Swimmer 100%: the curve ends at 3e+05 timesteps" in text
    assert "with its best at 40, below the level's 128.25." in text


def test_crossing_between_two_logged_points():
    # Hopper's 25% level is 877.45: below at 2e5 (800), above at 3e5 (900)
    curve = ([0, 1e5, 2e5, 3e5, 4e5], [0.0, 500.0, 800.0, 900.0, 1000.0])
    assert first_reach(curve, 877.45) == 3e5  # default: the first logged point at/above
    interpolated = first_reach(curve, 877.45, interpolate=True)
    assert interpolated == pytest.approx(2e5 + (877.45 - 800) / 100 * 1e5)
    assert 2e5 < interpolated < 3e5
    df = compare({"Hopper": curve}).set_index("pct_trpo_progress")
    assert df.loc[25, "ours_timesteps"] == 3e5
    assert df.loc[25, "ours_over_trpo"] == pytest.approx(3e5 / 7.29e5)
    assert df.loc[25, "ours_over_es_paper"] == pytest.approx(3e5 / 3.83e5)
    assert math.isnan(df.loc[50, "ours_timesteps"])  # 1718.16 never reached
    assert df.loc[50, "ours"] == "not reached in 4e+05 timesteps"


def test_edge_cases_of_first_reach():
    assert first_reach(([5.0, 6.0], [3.0, 4.0]), 2.0, interpolate=True) == 5.0  # starts above
    assert first_reach(([0.0, 1.0, 2.0], [1.0, 2.0, 3.0]), 2.0) == 1.0  # equal counts
    assert first_reach(([0.0, 1.0, 2.0], [np.nan, 5.0, 6.0]), 4.0) == 1.0  # NaN dropped
    with pytest.raises(ValueError):
        first_reach(([0.0, 2.0, 1.0], [1.0, 2.0, 3.0]), 2.0)  # timesteps must not go back
    with pytest.raises(KeyError):
        compare({"Ant": ([0.0], [0.0])})


def test_every_level_reached_gives_both_ratios():
    lv = levels("InvertedPendulum")
    curve = ([0, 5e4, 1e5, 2e5, 4e5], [5.0, lv[25], 600.0, 800.0, 1000.0])
    df = compare({"InvertedPendulum": curve}).set_index("pct_trpo_progress")
    assert list(df["ours_timesteps"]) == [5e4, 1e5, 2e5, 4e5]
    np.testing.assert_allclose(df["ours_over_trpo"], df["ours_timesteps"] / df["trpo_timesteps"])
    np.testing.assert_allclose(
        df["ours_over_es_paper"], df["ours_timesteps"] / df["es_timesteps_paper"]
    )
    assert list(df["es_over_trpo_paper"]) == [0.28, 0.52, 0.78, 0.88]


def test_mean_curve_averages_runs_on_a_common_grid():
    a = ([0, 10, 20], [0.0, 10.0, 20.0])
    b = ([5, 15, 25], [10.0, 20.0, 30.0])
    m = mean_curve([a, b])
    np.testing.assert_array_equal(m.timesteps, [5, 10, 15, 20])
    np.testing.assert_allclose(m.scores, [7.5, 12.5, 17.5, 22.5])
    with pytest.raises(ValueError):
        mean_curve([([0, 1], [0, 1]), ([2, 3], [0, 1])])


def test_plot_draws_curves_and_levels(tmp_path):
    pytest.importorskip("matplotlib")
    curves = {
        "Hopper": Curve(np.array([0, 1e6, 2e6]), np.array([10.0, 1000.0, 2000.0])),
        "Swimmer-v5": ([0, 1e6], [0.0, 50.0]),
    }
    out = tmp_path / "table1.png"
    fig = table1.plot(curves, out)
    assert out.stat().st_size > 0
    visible = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_title() for ax in visible] == ["Hopper", "Swimmer"]
    assert len(visible[0].get_lines()) >= 1 + 4  # our curve + four level lines


def test_plot_draws_each_seed_behind_the_mean(tmp_path):
    pytest.importorskip("matplotlib")
    a = Curve(np.array([0, 1e6, 2e6]), np.array([10.0, 1000.0, 2000.0]))
    b = Curve(np.array([0, 1e6, 2e6]), np.array([10.0, 3000.0, 4000.0]))
    mean = mean_curve([a, b])
    bare = table1.plot({"Hopper": mean})
    fig = table1.plot({"Hopper": mean}, tmp_path / "t.png", seeds={"Hopper-v5": [a, b]})
    ax = fig.axes[0]
    assert len(ax.get_lines()) == len(bare.axes[0].get_lines()) + 2
    drawn = {tuple(line.get_ydata()) for line in ax.get_lines()}
    assert {(10.0, 1000.0, 2000.0), (10.0, 3000.0, 4000.0)} <= drawn
    assert "single seeds" in [t.get_text() for t in ax.get_legend().get_texts()]


def _run(evals: list[float], final: dict | None) -> Run:
    progress = pd.DataFrame(
        {
            "steps": [100_000, 200_000, 300_000],
            "frames": [100_000, 200_000, 300_000],
            "eval_return_mean": evals,
            "theta_sha256": ["a", "b", "c"],  # after each generation's update
        }
    )
    config = {"env": {"kind": "mujoco"}}
    return Run(
        Path("r"),
        "InvertedPendulum",
        0,
        "table1",
        "pool",
        2,
        "finished",
        progress,
        final,
        {},
        config,
    )


def test_the_curve_ends_with_the_final_thetas_evaluation():
    # A logged generation evaluates the theta it started from: only eval.json has the last one.
    final = {"theta_sha256": "c", "training_frames": 300_000, "frames": 10_000, "mean": 1000.0}
    c = table1_report.curve(_run([20.0, 60.0, 230.0], final))
    assert c is not None
    assert c.timesteps.tolist() == [100_000, 200_000, 300_000, 310_000]
    assert c.scores.tolist() == [20.0, 60.0, 230.0, 1000.0]
    levels = table1.compare({"InvertedPendulum": c})
    assert (levels["ours_timesteps"] == 310_000).all()  # every level, at the final point only
    # An evaluation of another theta (a run extended after it) is not the curve's end.
    for other in ({**final, "theta_sha256": "b"}, {**final, "training_frames": 200_000}, None):
        c = table1_report.curve(_run([20.0, 60.0, 230.0], other))
        assert c is not None and c.timesteps.tolist() == [100_000, 200_000, 300_000]


def test_the_runs_list_gives_each_seeds_final_score():
    # The mean curve hides a seed stuck in a local optimum; its own evaluation shows it.
    final = {"mean": 1111.64, "std": 1.51, "scores": [1111.0] * 10, "theta_sha256": "c"}
    md = table1_report._runs_md([_run([20.0, 60.0, 230.0], final)], Path("."))
    assert "| final score (episodes) |" in md.splitlines()[0]
    assert "| 1111.6 ± 1.5 (10) |" in md.splitlines()[2]
    md = table1_report._runs_md([_run([20.0, 60.0, 230.0], None)], Path("."))
    assert "| – |" in md.splitlines()[2]


def test_a_level_the_first_logged_point_reaches_is_an_upper_bound():
    # HalfCheetah's 25% level is -1.35: the first logged generation (1e5) already scores 0.0, so
    # the curve crossed it somewhere before 1e5; its 50% level (793.55) is crossed at 2e5.
    curve = ([1e5, 2e5, 3e5], [0.0, 900.0, 1000.0])
    df = compare({"HalfCheetah": curve}).set_index("pct_trpo_progress")
    assert df.loc[25, "ours"] == "≤ 1e+05" and df.loc[25, "ours_timesteps"] == 1e5
    assert df.loc[25, "ours_upper_bound"]
    assert not df.loc[50, "ours_upper_bound"] and df.loc[50, "ours"] == "2e+05"
    assert not df.loc[75, "ours_upper_bound"]  # not reached is no bound either
    interpolated = compare({"HalfCheetah": curve}, interpolate=True).set_index("pct_trpo_progress")
    assert interpolated.loc[25, "ours"] == "≤ 1e+05"  # nothing before the first point to use
    md = table1.to_markdown(df.reset_index())
    row = next(line for line in md.splitlines() if line.startswith("| HalfCheetah | 25% |"))
    assert row.endswith(f"| ≤ 1e+05 | ≤ {1e5 / 9.05e5:.2f} | ≤ {1e5 / 1.36e5:.2f} |")
    assert table1.UPPER_BOUND_NOTE in md and "upper bound set by the logging step" in md
    # A table without such a cell has no such note.
    later = compare({"HalfCheetah": ([1e5, 2e5], [-10.0, 0.0])})
    assert not later["ours_upper_bound"].any()
    assert table1.UPPER_BOUND_NOTE not in table1.to_markdown(later)
