"""The pair-noise probe: its figures on known returns, and a real run of it at the smoke budget."""

from __future__ import annotations

import json

import numpy as np
import pytest

from es_atari.core.loop import train
from experiments import pair_noise

from .conftest import make_config


def test_summary_separates_repeatable_from_start_driven_differences():
    rng = np.random.default_rng(0)
    pairs = 200
    effect = rng.normal(0, 3, size=pairs)  # the perturbation's own effect on the return
    returns = np.zeros((pairs, pair_noise.REPEATS, 2, 2))
    returns[:, :, 0, 0] = effect[:, None] / 2  # shared starts: no start noise at all
    returns[:, :, 0, 1] = -effect[:, None] / 2
    noise = rng.normal(0, 3, size=(pairs, pair_noise.REPEATS, 2))  # independent: start noise
    returns[:, :, 1, 0] = effect[:, None] / 2 + noise[:, :, 0]
    returns[:, :, 1, 1] = -effect[:, None] / 2 + noise[:, :, 1]
    fig = pair_noise.summarise(returns)
    assert fig["shared"]["repeat_correlation"] == pytest.approx(1.0)
    # signal variance 9 against 9 + 2 * 9 in total: a third of d is repeatable
    assert 0.2 < fig["independent"]["repeat_correlation"] < 0.45
    assert fig["independent"]["difference_variance"] > 2 * fig["shared"]["difference_variance"]


@pytest.mark.slow
def test_probe_runs_on_a_checkpoint_and_never_overwrites(tmp_path, capsys):
    run_dir = train(
        make_config("budget=smoke", "game=Pong", "seed=0", "evaluate.at_end=false"),
        tmp_path / "run",
    )
    assert pair_noise.main([str(run_dir), "--pairs", "3", "--workers", "1"]) == 0
    report = json.loads((run_dir / "pair_noise.json").read_text())
    returns = np.array(report["returns"])
    assert returns.shape == (3, pair_noise.REPEATS, 2, 2)
    assert report["frames"] >= 3 * 8 * 150 * 4  # 8 episodes per pair, each >= 150 steps or over
    assert "repeat correlation" in capsys.readouterr().out
    before = (run_dir / "pair_noise.json").read_bytes()
    assert pair_noise.main([str(run_dir), "--pairs", "3", "--workers", "1"]) == 2
    assert "exists" in capsys.readouterr().err
    assert (run_dir / "pair_noise.json").read_bytes() == before
    assert pair_noise.main([str(tmp_path / "nope"), "--pairs", "3"]) == 2
