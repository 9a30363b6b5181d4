"""The report's Humanoid section (analysis/humanoid.py, analysis/humanoid_report.py): the curve
against timesteps and hours, the time to 6,000 beside the paper's, on hand-made run directories
written the way tests/test_mujoco_training.py's `_fake_mujoco_run` writes them."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from analysis import humanoid
from analysis.report import write_report
from analysis.runs import load_runs
from es_atari.core import runlog

from .conftest import make_config

MUJOCO = ("env=mujoco", "policy=mlp", "es=mujoco")
HEADING = "## Humanoid: 3D humanoid walking, time to 6,000"


def _fake_run(
    root: Path,
    task: str,
    seed: int,
    curve: list[tuple[int, float, float]],  # (timesteps, wall_s, eval_return_mean)
    *,
    budget: str = "humanoid",
    state: str = "finished",
    cpus: int | None = 2,
    final: dict | None = None,
    cpu_s: float | None = None,  # each generation's CPU seconds; None: a run logged before cpu_s
) -> Path:
    d = root / task / f"seed={seed}"
    cfg = make_config(*MUJOCO, f"budget={budget}", f"game={task}", f"seed={seed}")
    runlog.write_text(d / ".hydra" / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
    progress = runlog.ProgressLog(d / runlog.PROGRESS_FILE)
    for g, (steps, wall_s, score) in enumerate(curve):
        row = dict.fromkeys(runlog.PROGRESS_COLUMNS, 0)
        row.update(
            generation=g,
            frames=steps,
            steps=steps,
            wall_s=wall_s,
            eval_return_mean=score,
            pop_return_mean=score * 0.8,
            cpu_s=cpu_s,
        )
        progress.append(row)
    status = {"state": state, "frames": curve[-1][0], "updated": time.time()}
    runlog.write_json(d / runlog.STATUS_FILE, status)
    if cpus is not None:
        runlog.write_json(d / runlog.RUN_FILE, {"game": task, "seed": seed, "cpus": cpus})
    if final is not None:
        runlog.write_json(d / runlog.EVAL_FILE, final)
    return d


# seed 0 first reaches 6,000 in its third generation (3e6 timesteps, 1.5 h) and goes on above
# it; seed 1 peaks at 5,800 and was interrupted at 2e6 timesteps, 1 h.
WALKS = [(1_000_000, 1800, 1000.0), (2_000_000, 3600, 5500.0), (3_000_000, 5400, 6100.0)]
WALKS += [(4_000_000, 7200, 6500.0)]
STANDS = [(1_000_000, 1800, 800.0), (1_500_000, 2700, 5800.0), (2_000_000, 3600, 5200.0)]
FINAL = {"mean": 6400.0, "std": 50.0, "scores": [6400.0] * 10, "frames": 10_000}


@pytest.fixture
def no_projection(monkeypatch, tmp_path):
    monkeypatch.setattr(humanoid, "PROJECTION_FILE", tmp_path / "absent.json")


@pytest.fixture
def page(tmp_path, no_projection) -> str:
    root = tmp_path / "runs"
    _fake_run(root, "Humanoid", 0, WALKS, final=FINAL, cpu_s=1000.0)
    _fake_run(root, "Humanoid", 1, STANDS, state="interrupted", cpus=None)
    return write_report(load_runs([root]), tmp_path / "report", "test", reps=100).read_text()


def _row(text: str, start: str) -> list[str]:
    """The cells of the one table row of `text` that starts with `start`."""
    rows = [line for line in text.splitlines() if line.startswith(start)]
    assert len(rows) == 1, rows
    return [cell.strip() for cell in rows[0].strip("|").split("|")]


def test_the_section_shows_the_first_crossing_of_6000(page):
    assert HEADING in page and "# es-atari report: Table 2, Humanoid" in page
    section = page[page.index(HEADING) :]
    ours = _row(section, "| ES (ours), humanoid, seed 0 (finished)")
    assert ours[1] == "measured on this machine (2 cores)"
    assert ours[3] == "3,000,000 timesteps, 1.50 h"  # the first logged generation at >= 6,000
    # 2 CPUs x 90 minutes, and the workers' CPU time to that generation: 3 x 1,000 s
    assert ours[4] == "180 (50 of the workers' CPU time)"
    detail = _row(section, "| humanoid | 0 |")
    assert detail[2] == "finished" and detail[4] == "4,000,000" and detail[5] == "2.00"
    assert detail[8] == "6,500.0 (4,000,000 timesteps, 2.00 h)"  # the best, and where
    assert detail[9] == "3,000,000 timesteps, 1.50 h"
    assert detail[10] == "6,400.0 ± 50.0 (10)"  # eval.json


def test_a_run_that_does_not_reach_6000_says_so_and_how_far_it_got(page):
    section = page[page.index(HEADING) :]
    ours = _row(section, "| ES (ours), humanoid, seed 1 (interrupted: numbers so far)")
    assert ours[3] == "not reached in 2,000,000 timesteps (1.00 h) so far"
    assert ours[2] == "unknown" and ours[4].startswith("unknown")  # no run.json: no cpus
    detail = _row(section, "| humanoid | 1 |")
    assert detail[2] == "interrupted: numbers so far" and detail[10] == "–"
    assert detail[8] == "5,800.0 (1,500,000 timesteps, 0.75 h)"
    assert "not reached in" in detail[9]


def test_each_budgets_median_seed_counts_a_seed_without_6000_above_the_rest(page):
    from analysis.humanoid import median_seed

    section = page[page.index(HEADING) :]
    # 2 seeds, 1 there: the median falls between a crossing and a seed without one
    assert _row(section, "| humanoid | 2 | 1 |")[3] == "not reached by the median seed (yet)"

    def seeds(*hours: float | None) -> list[dict]:
        return [{"reached": h is not None, "reached_hours": h} for h in hours]

    assert median_seed(seeds(1.3, 5.97, None), "reached_hours") == 5.97
    assert median_seed(seeds(5.97, None, 1.3, 2.0, 0.5), "reached_hours") == 2.0
    assert median_seed(seeds(1.3, None, None), "reached_hours") is None
    assert median_seed(seeds(1.0, 2.0), "reached_hours") == 1.5
    # 3 seeds, 2 there, the third still to go on: the median so far is a bound
    from analysis.humanoid import medians
    from analysis.humanoid_report import medians_md

    def seed(hours: float | None, finished: bool = True) -> dict:
        there = hours is not None
        return {
            "budget": "humanoid_walk",
            "reached": there,
            "finished": finished,
            **{f"reached_{k}": (hours if there else None) for k in ("hours", "cpu_minutes")},
            "reached_timesteps": 1_000_000 * hours if there else None,
            "reached_cpu_minutes_measured": None,
        }

    table = medians_md(medians([seed(1.12), seed(5.97), seed(None, finished=False)]))
    cell = _row(table, "| humanoid_walk | 3 | 2 |")[3]
    assert cell == "5,970,000 timesteps, 5.97 h (at most: 1 seed(s) without 6,000 still to go on)"


def test_the_paper_rows_are_wall_clock_with_cpu_minutes(page):
    section = page[page.index(HEADING) :]
    es = _row(section, "| ES (paper), 1,440 CPUs")
    assert es[2] == "1,440" and es[3].startswith("10 min") and es[4] == "14,400"
    assert "wall-clock on the paper's cluster" in es[1] and "arXiv:1703.03864" in es[5]
    assert _row(section, "| ES (paper), 18 CPU cores")[4] == "11,826"
    a3c = _row(section, "| A3C, 32 cores")
    assert a3c[3].startswith("about 600 min") and a3c[4] == "about 19,200"
    assert "Mnih et al. 2016" in a3c[5]


def test_the_figure_is_written_and_linked(page, tmp_path):
    png = tmp_path / "report" / "figures" / "humanoid_curve.png"
    assert png.stat().st_size > 10_000 and png.with_suffix(".svg").is_file()
    assert "](figures/humanoid_curve.png)" in page


def test_no_projection_is_mentioned_without_its_file(page):
    assert "projection" not in page[page.index(HEADING) :].lower()


def test_a_projection_file_is_shown_as_a_projection(tmp_path, monkeypatch):
    projection = tmp_path / "humanoid_projection.json"
    projection.write_text(json.dumps({"text": "Walking in about 90 hours here.", "hours": 90}))
    monkeypatch.setattr(humanoid, "PROJECTION_FILE", projection)
    _fake_run(tmp_path / "runs", "Humanoid", 0, STANDS, state="running")
    text = write_report(load_runs([tmp_path / "runs"]), tmp_path / "r", "t", reps=100).read_text()
    assert "### Projection" in text and "Walking in about 90 hours here." in text
    assert "not a measurement" in text


def test_summary_json_has_the_humanoid_numbers(page, tmp_path):
    summary = json.loads((tmp_path / "report" / "summary.json").read_text())
    seeds = {r["seed"]: r for r in summary["humanoid"]["runs"]}
    assert seeds[0]["reached_timesteps"] == 3_000_000 and seeds[0]["reached_hours"] == 1.5
    assert seeds[1]["reached"] is False and seeds[1]["cpus"] is None
    assert {r["cpus"] for r in summary["humanoid"]["paper"]} == {1440, 18, 32, 48}
    assert "table1" not in summary  # Humanoid is no Table 1 task


def test_no_humanoid_section_without_humanoid_runs(tmp_path, no_projection):
    root = tmp_path / "runs"
    _fake_run(root, "Hopper", 0, [(100_000, 60, 10.0), (300_000, 180, 20.0)], budget="table1")
    text = write_report(load_runs([root]), tmp_path / "report", "test", reps=100).read_text()
    assert "## Table 1: MuJoCo" in text
    assert "Humanoid" not in text
    assert not (tmp_path / "report" / "figures" / "humanoid_curve.png").exists()


def test_a_humanoid_run_is_not_in_table1(tmp_path, no_projection):
    root = tmp_path / "runs"
    _fake_run(root, "Humanoid", 0, STANDS)
    _fake_run(root, "Hopper", 0, [(100_000, 60, 10.0), (300_000, 180, 20.0)], budget="table1")
    text = write_report(load_runs([root]), tmp_path / "report", "test", reps=100).read_text()
    table1 = text[text.index("## Table 1") : text.index(HEADING)]
    assert "Humanoid" not in table1 and "| Hopper | 0 |" in table1


def test_the_reference_rows_and_their_cpu_minutes():
    df = humanoid.paper().set_index("cpus")
    assert df.loc[1440, "minutes_to_6000"] == 10 and df.loc[18, "minutes_to_6000"] == 657
    assert df.loc[32, "minutes_to_6000"] == 600 and bool(df.loc[32, "approximate"])
    assert df.loc[48, "minutes_to_6000"] == 21  # ARS (Mania et al. 2018)
    assert list(df["cpu_minutes"]) == [14_400, 11_826, 19_200, 1_008]


def _ars_log(folder: Path, name: str, rows: list[tuple[float, int, float]]) -> None:
    """A log in ARS's own layout (modestyachts/ARS trained_policies/Humanoid-v1/<name>/log.txt):
    rows of (Time seconds, timesteps, AverageReward)."""
    path = folder / "trained_policies" / "Humanoid-v1" / name / "log.txt"
    path.parent.mkdir(parents=True)
    head = (
        "Time\tIteration\tAverageReward\tStdRewards\tMaxRewardRollout\tMinRewardRollout\ttimesteps"
    )
    lines = [head] + [
        f"{t}\t{10 * (i + 1)}\t{r}\t1.0\t{r + 1}\t{r - 1}\t{steps}"
        for i, (t, steps, r) in enumerate(rows)
    ]
    path.write_text("\n".join(lines) + "\n")


def test_ars_logs_are_read_summarised_and_drawn_beside_ours(tmp_path, no_projection):
    ars = tmp_path / "ARS"
    _ars_log(ars, "fast", [(360.0, 1_000_000, 900.0), (720.0, 2_000_000, 6200.0)])
    _ars_log(ars, "slow", [(360.0, 1_000_000, 500.0), (1800.0, 5_000_000, 6000.0)])
    _ars_log(ars, "never", [(360.0, 1_000_000, 300.0)])
    (ars / "trained_policies" / "Humanoid-v1" / "other.txt").write_text("not a log")
    summary = humanoid.ars_summary(humanoid.ars_logs(ars))
    assert (summary["logs"], summary["reached"]) == (3, 2)
    assert (summary["timesteps_min"], summary["timesteps_max"]) == (2_000_000, 5_000_000)
    assert summary["timesteps_median"] == 3_500_000 and summary["hours_median"] == 0.35
    root = tmp_path / "runs"
    _fake_run(root, "Humanoid", 0, WALKS, final=FINAL)
    out = tmp_path / "report"
    text = write_report(load_runs([root]), out, "test", reps=100, ars_logs=ars).read_text()
    assert "2 of 3 reach 6,000, at 2,000,000 to 5,000,000 timesteps (median 3,500,000" in text
    assert json.loads((out / "summary.json").read_text())["humanoid"]["ars_logs"]["reached"] == 2
    assert (out / "figures" / "humanoid_curve.png").stat().st_size > 10_000
