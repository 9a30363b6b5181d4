"""Humanoid on few cores (budget=humanoid_walk): ARS's update as an `es.update` option, the
survival bonus shifted out of training rewards only, a linear policy, and the target stop."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from es_atari.blocks.normalised import NormalisedSpec
from es_atari.blocks.obstat import ObStat
from es_atari.core import runlog, strategy
from es_atari.core.config import ConfigError, PlayConfig, to_config
from es_atari.core.loop import train
from es_atari.core.replica import EVAL_MEMBER
from es_atari.core.validation import validate
from es_atari.mujoco import files as mujoco_files
from es_atari.mujoco.replica import MujocoReplica, MujocoTask

from .conftest import make_config
from .test_strategy import ArrayNoise, params

# The new budget at a size the suite can afford: 4 pairs of which the best 3 are kept, short
# episodes, a 1M-value noise table (the linear policy has 348 * 17 + 17 parameters).
WALK = (
    "env=mujoco",
    "policy=mlp",
    "es=mujoco",
    "budget=humanoid_walk",
    "game=Humanoid",
    "seed=0",
    "budget.generations=3",
    "es.population=8",
    "es.episodes_per_batch=8",
    "es.wave_episodes=8",
    "es.top_directions=3",
    "es.eval_episodes=1",
    "es.episode_cap.initial=40",
    "es.noise.size=1000000",
    "evaluate.at_end=false",
    "checkpoint.every=1",
)


def _shas(run_dir) -> list[str]:
    return pd.read_csv(run_dir / runlog.PROGRESS_FILE)["theta_sha256"].tolist()


# --- ARS's update (es_atari/core/strategy.py) --------------------------------------------------


def test_ars_keeps_the_pairs_with_the_best_member_in_member_order():
    returns = np.array([[1.0, 5.0], [4.0, 0.0], [2.0, 2.0], [5.0, -9.0]])
    np.testing.assert_array_equal(strategy.ars_kept_pairs(returns, 2), [0, 3])
    np.testing.assert_array_equal(strategy.ars_kept_pairs(returns, None), [0, 1, 2, 3])
    np.testing.assert_array_equal(strategy.ars_kept_pairs(returns, 9), [0, 1, 2, 3])
    tied = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 0.0]])  # a tie goes to the earlier pair
    np.testing.assert_array_equal(strategy.ars_kept_pairs(tied, 1), [0])


def test_ars_step_is_lr_over_b_sigma_r_times_the_return_differences():
    rng = np.random.default_rng(0)
    dim, values = 5, rng.standard_normal(64).astype(np.float32)
    noise, indices = ArrayNoise(values), np.array([3, 10, 20, 40])
    returns = np.array([[1.0, 5.0], [4.0, 0.0], [2.0, 2.0], [5.0, -9.0]])
    p = params(population=8, update="ars", top_directions=2, learning_rate=0.02)
    state = strategy.init_state(np.ones(dim, np.float32))
    new, info = strategy.tell(state, p, noise, indices, returns)
    kept = returns[[0, 3]]
    direction = sum(
        (f_plus - f_minus) * values[i : i + dim].astype(np.float64)
        for (f_plus, f_minus), i in zip(kept, indices[[0, 3]], strict=True)
    ) / (2 * np.std(kept))
    np.testing.assert_allclose(new.theta, 1.0 + 0.02 * direction, rtol=1e-5)
    assert new.adam.t == 0 and new.generation == 1  # no Adam
    assert info.update_norm == pytest.approx(0.02 * np.linalg.norm(direction), rel=1e-5)


def test_ars_gradient_of_a_range_is_that_range_of_the_whole():
    values = np.random.default_rng(1).standard_normal(200).astype(np.float32)
    p = params(population=8, update="ars", top_directions=3, gradient_block=4)
    indices, returns = np.array([0, 30, 60, 90]), np.array([[3.0, 1], [0, 2], [5, 5], [1, 9]])
    whole = strategy.estimate_gradient(returns, indices, ArrayNoise(values), 50, p)
    part = strategy.estimate_gradient(returns, indices, ArrayNoise(values), 50, p, 10, 33)
    assert np.array_equal(part, whole[10:33])


def test_ars_with_all_returns_equal_takes_no_step():
    p = params(population=4, update="ars")
    state = strategy.init_state(np.ones(3, np.float32))
    noise = ArrayNoise(np.ones(20, np.float32))
    new, _ = strategy.tell(state, p, noise, np.array([0, 5]), np.full((2, 2), 7.0))
    assert np.array_equal(new.theta, state.theta)


# --- the config --------------------------------------------------------------------------------


def test_the_walk_budget_is_a_linear_policy_with_ars_and_the_shift():
    config = to_config(make_config(*WALK[:6]))
    validate(config)
    assert list(config.policy.hidden) == [] and config.es.update == "ars"
    assert (config.es.reward_shift, config.es.calc_obstat_prob) == (5.0, 1.0)
    assert (config.es.population, config.es.top_directions) == (460, 230)


@pytest.mark.parametrize(
    ("override", "needle"),
    [
        ("es.update=sgd", "es.update='sgd' is invalid; valid: openai, ars"),
        ("es.top_directions=5", "es.top_directions=5 is invalid; valid: null (every pair)"),
        ("es.reward_shift=-1", "es.reward_shift=-1.0 is invalid"),
        ("budget.target_return=nan", "budget.target_return=nan is invalid"),
    ],
)
def test_bad_walk_settings_are_refused_in_one_line(override, needle):
    with pytest.raises(ConfigError) as e:
        validate(to_config(make_config(*WALK, override)))
    assert needle in str(e.value) and "\n" not in str(e.value)


# --- the shift touches training rewards only ---------------------------------------------------


def test_the_survival_bonus_is_subtracted_from_training_rollouts_only(tmp_path):
    def episodes(shift: float):
        config = to_config(make_config(*WALK, f"es.reward_shift={shift}"))
        norm = ObStat.initial(348).normalization()
        replica = MujocoReplica(NormalisedSpec(PlayConfig.of(config), str(tmp_path), norm))
        try:
            tasks = [MujocoTask(0, 0, 17, 40), MujocoTask(0, 1, 17, 40), MujocoTask(0, -1, -1, 40)]
            assert tasks[2].member == EVAL_MEMBER
            return [replica.run(t).episode for t in tasks]
        finally:
            replica.close()

    plain, shifted = episodes(0.0), episodes(5.0)
    for a, b in zip(plain[:2], shifted[:2], strict=True):  # training: the shift, a step
        assert a.steps == b.steps and b.episode_return == pytest.approx(
            a.episode_return - 5.0 * a.steps, abs=1e-9
        )
    assert shifted[2] == plain[2]  # the evaluation: the task's own reward, untouched


# --- the budget through the loop ---------------------------------------------------------------


def test_a_humanoid_walk_smoke_run_is_the_same_on_serial_and_pool(tmp_path):
    serial = train(make_config(*WALK, "backend=serial"), tmp_path / "serial")
    pool = train(make_config(*WALK, "backend=pool", "backend.workers=2"), tmp_path / "pool")
    assert len(set(_shas(serial))) == 3 and _shas(serial) == _shas(pool)
    stats = [runlog.read_json(d / mujoco_files.OBSTAT_FILE) for d in (serial, pool)]
    assert stats[0] == stats[1]
    assert stats[0]["count"] > 3 * 8 * 10  # every training rollout recorded
    assert runlog.read_json(serial / runlog.RUN_FILE)["n_params"] == 348 * 17 + 17
    for run_dir in (serial, pool):  # the workers' CPU time, measured in their processes
        cpu = pd.read_csv(run_dir / runlog.PROGRESS_FILE)["cpu_s"]
        assert (cpu > 0).all()


def test_target_return_stops_after_the_first_generation_that_reaches_it(tmp_path):
    run_dir = train(make_config(*WALK, "budget.target_return=-1000000"), tmp_path / "t")
    df = pd.read_csv(run_dir / runlog.PROGRESS_FILE)
    assert len(df) == 1 and df["eval_return_mean"][0] >= -1e6
    assert runlog.read_json(run_dir / runlog.STATUS_FILE)["state"] == "finished"
    # the same command again finds the target met and trains no further
    train(make_config(*WALK, "budget.target_return=-1000000"), run_dir)
    assert len(pd.read_csv(run_dir / runlog.PROGRESS_FILE)) == 1


# --- every rollout's statistics, exact and fast (es_atari/blocks/obstat.py) ---------------------


def test_fast_statistics_equal_one_python_integer_per_entry():
    from es_atari.blocks.obstat import SUM_SHIFT, _fixed, _fixed_square

    rng = np.random.default_rng(0)
    extremes = [0.0, -0.0, 5e-324, -5e-324, 1e-310, 1.7e308, -1.7e308, 2.2250738585072014e-308]
    cases = [
        rng.standard_normal((600, 30)) * rng.lognormal(0, 6, (1, 30)),  # more rows than a chunk
        np.array([extremes] * 300),
        rng.standard_normal((257, 2)) * 1e-300,
        np.zeros((0, 4)),
    ]
    for a in cases:
        cols = a.T.tolist()
        stat = ObStat.from_observations(a)
        assert stat.sum == tuple(sum(_fixed(x, SUM_SHIFT) for x in c) for c in cols)
        assert stat.sumsq == tuple(sum(_fixed_square(x) for x in c) for c in cols)
        assert stat.count == a.shape[0] << SUM_SHIFT


# --- carrying a long run across machines (es_atari/carry.py) -----------------------------------


def test_a_carried_checkpoint_resumes_on_a_fresh_copy_bit_for_bit(tmp_path):
    import shutil

    from es_atari import carry

    whole = train(make_config(*WALK, "budget.generations=4"), tmp_path / "whole")
    first = train(make_config(*WALK, "budget.generations=2"), tmp_path / "first")
    carried = carry.pack(first)
    assert carried.name == carry.CARRIED_FILE
    # what a clone has: everything git keeps, no checkpoints
    clone = tmp_path / "clone"
    shutil.copytree(first, clone, ignore=shutil.ignore_patterns(runlog.CHECKPOINT_DIR))
    assert carry.unpack(clone) == 2
    with pytest.raises(carry.CarryError, match="already holds checkpoint 2"):
        carry.unpack(clone)  # nothing older overwrites what is there
    train(make_config(*WALK, "budget.generations=4"), clone)
    assert _shas(clone) == _shas(whole)
    assert carry.main(["unpack", str(tmp_path / "nowhere")]) == 1


# --- the kind's state at the seam: opaque to the core, migrated from old manifests --------------


def test_a_checkpoint_written_before_the_kind_state_was_opaque_resumes_bit_for_bit(tmp_path):
    import json

    from es_atari.core import checkpoint

    whole = train(make_config(*WALK, "budget.generations=3"), tmp_path / "whole")
    old = train(make_config(*WALK, "budget.generations=2"), tmp_path / "old")
    for generation in checkpoint.checkpoints(old):  # as manifests were written until 2026-12-24
        manifest_path = checkpoint.npz_path(old, generation).with_suffix(".json")
        manifest = json.loads(manifest_path.read_text())
        kind_state = manifest["driver"].pop("kind_state")  # None in generation 0's
        manifest["driver"]["obstat"] = kind_state and kind_state["obstat"]
        manifest_path.write_text(json.dumps(manifest))
    saved = checkpoint.latest_valid(old)["driver"]
    assert checkpoint.DriverState.from_saved(saved).kind_state == {"obstat": saved["obstat"]}
    train(make_config(*WALK, "budget.generations=3"), old)
    assert _shas(old) == _shas(whole)
    assert runlog.read_json(old / "obstat_final.json") == runlog.read_json(
        whole / "obstat_final.json"
    )


def test_a_checkpoint_npz_with_the_old_run_state_key_loads(tmp_path):
    import io

    from es_atari.core import checkpoint

    state = strategy.init_state(np.arange(4, dtype=np.float32))
    batch = np.ones((2, 3), np.uint8)
    buf = io.BytesIO()
    np.savez(  # as checkpoints were written until 2026-12-24
        buf,
        theta=state.theta,
        adam_m=state.adam.m,
        adam_v=state.adam.v,
        adam_t=np.int64(0),
        generation=np.int64(0),
        reference_batch=batch,
    )
    (tmp_path / "old.npz").write_bytes(buf.getvalue())
    loaded, run_state = checkpoint.load_replica_state(tmp_path / "old.npz")
    assert np.array_equal(loaded.theta, state.theta) and np.array_equal(run_state, batch)
    checkpoint.save_replica_state(tmp_path / "new.npz", state, batch)
    assert np.array_equal(checkpoint.load_replica_state(tmp_path / "new.npz")[1], batch)
