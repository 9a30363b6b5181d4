"""experiments/survey/collect.py: a finished survey game lands in runs/results/survey with its logs
and config, once; its policy only when it qualifies; an unfinished game waits."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from experiments.survey import collect
from tests.conftest import ROOT

SURVEY = ROOT / "runs" / "results" / "survey"


def test_the_policy_rule_keeps_half_the_paper_gain_and_not_less():
    keep, words = collect.keeps_policy(SURVEY / "BeamRider" / "seed=0")  # 65.7% of the gain
    assert keep and "share 65.7%" in words
    keep, words = collect.keeps_policy(SURVEY / "Amidar" / "seed=0")  # above random, 45.2%
    assert not keep and "share 45.2%" in words
    keep, _ = collect.keeps_policy(SURVEY / "BankHeist" / "seed=0")  # below random play
    assert not keep


def _copy_game(game: str, sweep: Path) -> Path:
    run_dir = sweep / game / "seed=0"
    shutil.copytree(SURVEY / game / "seed=0", run_dir)
    (run_dir / "checkpoints").mkdir()
    (run_dir / "checkpoints" / "ckpt-000010.npz").write_bytes(b"never committed")
    return run_dir


def test_finished_games_are_copied_once_with_their_config_and_no_checkpoints(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
):
    sweep, results = tmp_path / "sweep", tmp_path / "results"
    monkeypatch.setattr(collect, "RESULTS", results)
    _copy_game("BeamRider", sweep)
    _copy_game("Amidar", sweep)
    running = _copy_game("Asterix", sweep)
    status = json.loads((running / "status.json").read_text())
    (running / "status.json").write_text(json.dumps({**status, "state": "running"}))

    assert collect.main([str(sweep), "--no-commit"]) == 0
    assert sorted(p.name for p in results.iterdir()) == ["Amidar", "BeamRider"]
    beam, amidar = results / "BeamRider" / "seed=0", results / "Amidar" / "seed=0"
    for run_dir in (beam, amidar):
        assert (run_dir / ".hydra" / "config.yaml").exists()
        assert (run_dir / "eval.json").exists() and not (run_dir / "checkpoints").exists()
    assert (beam / "theta_final.npy").exists() and (beam / "vbn_reference.npz").exists()
    assert not (amidar / "theta_final.npy").exists()

    (beam / "train.log").write_text("kept as committed")
    assert collect.collect(sweep / "BeamRider" / "seed=0", commit=False) is False
    assert (beam / "train.log").read_text() == "kept as committed"


def test_a_missing_sweep_directory_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture):
    assert collect.main([str(tmp_path / "none")]) == 2
    assert capsys.readouterr().err.count("\n") == 1
