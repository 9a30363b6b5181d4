"""Behaviour pinned by hash: theta after every generation of two fixed runs.

The values were recorded with the code as it stood before the redesign of the driver, the
backends and the config path (commit 70f9104), so any change that alters what a run computes,
by one bit, fails here. A change that is meant to alter results must say so and record new
values, with the reason, in its commit.
"""

from __future__ import annotations

import pandas as pd
import pytest

from es_atari.core import runlog
from es_atari.core.loop import train

from .conftest import make_config

SMOKE_SHA256 = [
    "b076e6bc5c37b2123f34920b1b49d81d9db6258bae6a45f1034d90223dbf2ecf",
    "d0b734be4e6d1ff1532a9a20c65e9710e24c6943c27fa502d591413ffecfa997",
    "c6a60d03fd4d9a47d4db13a764f42acd39d524990ecd026849e163df5e02b9e4",
]
SMOKE_FRAMES = [4945, 9922, 14828]

# The first 3 generations of `make reproduce GAME=Pong` (the `local` budget, seed 0): the
# full network, the 250M-value noise table, 40 episodes under the 1,000-step cap
# (three updates: each generation more costs the suite about 15 s of both cores).
LOCAL_SHA256 = [
    "1bab724768692a562ffc407c6065fca248ce74b85677b6e94295c3f4c12fc38b",
    "e7ad1c0e1f90d3affdefe7585460ce2080528a9b0a10520e2e77e3d691d1d008",
    "3de19c425d1f16b601d2f111e832bce6dae6aa5829256ada9925d1d05d7a8362",
]
LOCAL_FRAMES = [134753, 272507, 407383]


def _logged(run_dir) -> tuple[list[str], list[int]]:
    df = pd.read_csv(run_dir / runlog.PROGRESS_FILE)
    return df["theta_sha256"].tolist(), df["frames"].tolist()


@pytest.mark.slow
def test_smoke_run_hashes_unchanged(tmp_path):
    config = make_config("game=Pong", "budget=smoke", "seed=0", "backend=serial")
    run_dir = train(config, tmp_path / "smoke")
    assert _logged(run_dir) == (SMOKE_SHA256, SMOKE_FRAMES)


@pytest.mark.slow
def test_local_pong_first_generations_unchanged(tmp_path):
    config = make_config(
        "game=Pong",
        "budget=local",
        "seed=0",
        "backend=pool",
        "budget.generations=3",
        "evaluate.at_end=false",
    )
    run_dir = train(config, tmp_path / "local")
    assert _logged(run_dir) == (LOCAL_SHA256, LOCAL_FRAMES)
