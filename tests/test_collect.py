"""experiments/collect.py: a finished run lands in the results directory with its logs and
config, once; an Atari policy only when the game qualifies, a MuJoCo one always; an unfinished
run waits."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from es_atari import runlog
from es_atari.train import train
from experiments import collect
from tests.conftest import ROOT, make_config

SURVEY = ROOT / "runs" / "results" / "survey"


def test_the_atari_policy_rule_keeps_half_the_paper_gain_and_not_less():
    files, words = collect.policy_kept(SURVEY / "BeamRider" / "seed=0", SURVEY)  # 65.7%
    assert files == collect.ATARI_POLICY and "share 65.7%" in words
    files, words = collect.policy_kept(SURVEY / "Amidar" / "seed=0", SURVEY)  # above random, 45.2%
    assert files == () and "share 45.2%" in words
    files, _ = collect.policy_kept(SURVEY / "BankHeist" / "seed=0", SURVEY)  # below random play
    assert files == ()


def test_no_more_atari_policies_than_the_cap(tmp_path: Path):
    for i in range(collect.MAX_POLICIES):
        (tmp_path / f"Game{i}" / "seed=0").mkdir(parents=True)
        (tmp_path / f"Game{i}" / "seed=0" / runlog.FINAL_THETA_FILE).write_bytes(b"")
    files, words = collect.policy_kept(SURVEY / "BeamRider" / "seed=0", tmp_path)
    assert files == () and "keep False" in words


def _copy_game(game: str, sweep: Path) -> Path:
    run_dir = sweep / game / "seed=0"
    shutil.copytree(SURVEY / game / "seed=0", run_dir)
    (run_dir / "checkpoints").mkdir()
    (run_dir / "checkpoints" / "ckpt-000010.npz").write_bytes(b"never committed")
    return run_dir


def test_finished_games_are_copied_once_with_their_config_and_no_checkpoints(tmp_path: Path):
    sweep, results = tmp_path / "sweep", tmp_path / "results"
    _copy_game("BeamRider", sweep)
    _copy_game("Amidar", sweep)
    running = _copy_game("Asterix", sweep)
    status = json.loads((running / "status.json").read_text())
    (running / "status.json").write_text(json.dumps({**status, "state": "running"}))

    assert collect.main([str(sweep), str(results), "--no-commit"]) == 0
    assert sorted(p.name for p in results.iterdir()) == ["Amidar", "BeamRider"]
    beam, amidar = results / "BeamRider" / "seed=0", results / "Amidar" / "seed=0"
    for run_dir in (beam, amidar):
        assert (run_dir / ".hydra" / "config.yaml").exists()
        assert (run_dir / "eval.json").exists() and not (run_dir / "checkpoints").exists()
    assert (beam / "theta_final.npy").exists() and (beam / "vbn_reference.npz").exists()
    assert not (amidar / "theta_final.npy").exists()

    (beam / "train.log").write_text("kept as committed")
    assert collect.collect(sweep / "BeamRider" / "seed=0", results, commit=False) is False
    assert (beam / "train.log").read_text() == "kept as committed"


@pytest.mark.slow
def test_a_mujoco_run_brings_its_policy_and_observation_statistics(tmp_path: Path):
    sweep, results = tmp_path / "sweep", tmp_path / "results"
    config = make_config(
        "env=mujoco",
        "policy=mlp",
        "es=mujoco",
        "budget=mujoco_smoke",
        "game=InvertedPendulum",
        "backend=serial",
    )
    train(config, sweep / "InvertedPendulum" / "seed=0")
    assert collect.main([str(sweep), str(results), "--no-commit"]) == 0
    run_dir = results / "InvertedPendulum" / "seed=0"
    assert (run_dir / runlog.FINAL_THETA_FILE).exists() and (run_dir / runlog.OBSTAT_FILE).exists()
    assert not (run_dir / runlog.REFERENCE_BATCH_FILE).exists()


def test_a_missing_sweep_directory_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture):
    assert collect.main([str(tmp_path / "none"), str(tmp_path / "results")]) == 2
    assert capsys.readouterr().err.count("\n") == 1
