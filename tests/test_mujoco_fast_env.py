"""The fast env path (es_atari/mujoco/fast.py, ``HumanoidV5Step``) against gymnasium's own
``step``: the same observations, rewards and terminations, bit for bit, step for step."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

gym = pytest.importorskip("gymnasium")
pytest.importorskip("mujoco")

from es_atari.blocks.obstat import ObNorm, ObStat  # noqa: E402
from es_atari.mujoco.env import MujocoEnv, run_episode, task_policy  # noqa: E402
from es_atari.mujoco.fast import HumanoidV5Step, _numpy_agrees  # noqa: E402

COMMITTED = Path(__file__).resolve().parents[1] / "runs/results/humanoid/Humanoid/seed=0"

Actions = Callable[[np.ndarray, np.random.Generator], np.ndarray]


def _lockstep(
    actions: Actions, episodes: int, seed: int = 0, compiled: bool = True, **make_kwargs: object
) -> int:
    """Play ``episodes`` episodes in gymnasium's env and in the fast wrapper side by side, the
    same seeds and actions (chosen from gymnasium's observation); assert every step equal.
    Returns the steps compared."""
    ref = gym.make("Humanoid-v5", disable_env_checker=True, **make_kwargs).unwrapped
    fast = MujocoEnv("Humanoid-v5", **make_kwargs)
    assert isinstance(fast._fast, HumanoidV5Step)
    if not compiled:  # numpy's own calls: the path where the compiled kernels disagree
        fast._fast = HumanoidV5Step(fast._env, compiled=False)
    assert fast._fast.compiled == (compiled and _numpy_agrees())
    rng = np.random.default_rng(seed)
    compared = 0
    for episode in range(episodes):
        ob_ref, _ = ref.reset(seed=seed + episode)
        ob = fast.reset(seed + episode)
        assert np.array_equal(ob, ob_ref)
        ret = 0.0
        for _ in range(fast.max_episode_steps):
            a = actions(ob_ref, rng)
            ob_ref, r_ref, term_ref, trunc_ref, _ = ref.step(a.copy())
            ob, r, done = fast.step(a.copy())
            assert ob.dtype == ob_ref.dtype == np.float64
            assert ob.tobytes() == ob_ref.tobytes()  # bit for bit, signed zeros included
            assert np.float64(r).tobytes() == np.float64(r_ref).tobytes()
            assert fast.terminated == term_ref and not trunc_ref
            ret += r_ref
            compared += 1
            if done:
                break
        assert fast.episode_return == ret
    ref.close()
    fast.close()
    return compared


@pytest.mark.parametrize("compiled", [True, False])
def test_random_actions_give_gymnasiums_steps_bit_for_bit(compiled: bool) -> None:
    """Uniform actions over twice the control range: MuJoCo clamps the control, while the
    control cost reads the unclamped ``data.ctrl``, as gymnasium's does."""
    uniform: Actions = lambda ob, rng: rng.uniform(-0.8, 0.8, 17)  # noqa: E731
    assert _lockstep(uniform, episodes=8, compiled=compiled) > 100


def test_the_compiled_kernels_agree_with_numpy_here() -> None:
    """On this machine's numpy the compiled kernels are numpy's sums (else the env falls back
    to numpy's own calls, still exact, and this test says so)."""
    assert _numpy_agrees()


def test_zero_and_constant_actions_give_gymnasiums_steps_bit_for_bit() -> None:
    assert _lockstep(lambda ob, rng: np.zeros(17), episodes=2, seed=5) > 20
    assert _lockstep(lambda ob, rng: np.full(17, 0.4), episodes=2, seed=7) > 20


def test_a_linear_policy_gives_gymnasiums_steps_bit_for_bit() -> None:
    env = MujocoEnv("Humanoid-v5")
    policy = task_policy(env, "Humanoid", hidden=())
    theta = np.random.default_rng(3).normal(0, 0.05, policy.num_params).astype(np.float32)
    act = policy.forward(policy.unflatten(theta), ObNorm.identity(env.ob_dim))
    env.close()
    assert _lockstep(lambda ob, rng: act(ob).astype(np.float64), episodes=4, seed=11) > 40


@pytest.mark.skipif(not (COMMITTED / "theta_final.npy").exists(), reason="no committed run")
def test_the_committed_humanoid_policy_gives_gymnasiums_steps_bit_for_bit() -> None:
    """The committed 256-256 run's policy: longer episodes (about 100 steps), with contacts."""
    env = MujocoEnv("Humanoid-v5")
    policy = task_policy(env, "Humanoid", hidden=(256, 256))
    env.close()
    theta = np.load(COMMITTED / "theta_final.npy")
    import json

    exact = json.loads((COMMITTED / "obstat_final.json").read_text())["exact"]
    act = policy.forward(policy.unflatten(theta), ObStat.from_dict(exact).normalization())
    noisy: Actions = lambda ob, rng: act(ob).astype(np.float64) + 0.01 * rng.standard_normal(17)  # noqa: E731
    assert _lockstep(noisy, episodes=2, seed=21) > 150


def test_run_episode_is_the_same_on_either_path() -> None:
    """A whole rollout, recording its observations, on the fast path and on gymnasium's step."""
    results = []
    for fast in (True, False):
        env = MujocoEnv("Humanoid-v5", fast=fast)
        assert (env._fast is not None) == fast
        policy = task_policy(env, "Humanoid", hidden=())
        theta = policy.init(0)
        norm = ObStat.initial(env.ob_dim).normalization()
        rng = np.random.default_rng(4)
        results.append(
            [run_episode(env, policy, theta, norm, rng, 0.01, record_prob=1.0) for _ in range(3)]
        )
        env.close()
    assert results[0] == results[1]


def test_the_fast_path_honours_gymnasiums_keywords() -> None:
    """Humanoid-v5's ``gym.make`` keywords reach the fast step through the env's settings."""
    kwargs = {
        "include_cinert_in_observation": False,
        "include_cfrc_ext_in_observation": False,
        "exclude_current_positions_from_observation": False,
        "contact_cost_range": (0.0, 1e-3),
        "healthy_z_range": (0.9, 2.0),
    }
    assert _lockstep(lambda ob, rng: rng.uniform(-0.4, 0.4, 17), episodes=3, **kwargs) > 30


def test_other_tasks_keep_gymnasiums_step() -> None:
    env = MujocoEnv("Hopper-v5")
    assert env._fast is None
    env.close()


def test_rendering_works_on_the_fast_path_and_moves_nothing() -> None:
    """A video renders the fast path's state (``env.render()``), and the rollout is the same."""
    import os

    from es_atari.core.evaluation import EvaluationError
    from es_atari.mujoco.evaluation import check_offscreen_gl

    os.environ.setdefault("MUJOCO_GL", "egl")
    try:  # a machine without a headless OpenGL
        check_offscreen_gl()
    except EvaluationError as e:
        pytest.skip(str(e))
    out = []
    for size in ({}, {"render_mode": "rgb_array", "width": 64, "height": 64}):
        env = MujocoEnv("Humanoid-v5", **size)
        assert env._fast is not None
        policy = task_policy(env, "Humanoid", hidden=())
        screens: list[np.ndarray] | None = [] if size else None
        norm = ObNorm.identity(env.ob_dim)
        rng = np.random.default_rng(9)
        out.append(
            run_episode(
                env, policy, policy.init(1), norm, rng, 0.01, screens=screens, max_screens=5
            )
        )
        if screens is not None:
            assert len(screens) == 5 and screens[0].shape == (64, 64, 3)
            assert screens[0].std() > 0 and not np.array_equal(screens[0], screens[-1])
        env.close()
    assert out[0] == out[1]


def test_sum_of_squares_is_numpys_sum_bit_for_bit() -> None:
    """``sum_of_squares`` against ``np.sum(np.square(x))`` at every size through numpy's
    pairwise blocks (8, 128) and its recursion, with terms over 60 binary orders of magnitude
    (so that any other order of addition rounds differently), and Humanoid's 2-D cfrc_ext."""
    from es_atari.mujoco.fast import sum_of_squares

    rng = np.random.default_rng(0)
    for n in [*range(300), 1000, 4099]:
        for _ in range(3):
            x = rng.standard_normal(n) * np.exp2(rng.integers(-30, 30, n))
            assert np.float64(sum_of_squares(x)).tobytes() == np.sum(np.square(x)).tobytes()
    y = rng.standard_normal((14, 6)) * np.exp2(rng.integers(-30, 30, (14, 6)))
    assert sum_of_squares(y.reshape(-1)) == np.sum(np.square(y))
    assert sum_of_squares(np.zeros(0)) == 0.0 and sum_of_squares(np.array([-0.0])) == 0.0


def test_packed_statistics_pickle_small_and_merge_exactly() -> None:
    """A rollout's increment travels packed (es_atari/blocks/obstat.py) and ``merge`` adds the
    packed ones at once: the same integers as adding them one by one, or as one accumulator."""
    import pickle

    from es_atari.blocks.obstat import merge

    rng = np.random.default_rng(2)
    arrays = []
    for k in range(25):
        rows = int(rng.integers(0, 60))
        a = rng.standard_normal((rows, 40)) * np.exp2(rng.integers(-60, 60, (rows, 40)))
        a[:, 30:] = 0.0
        if k % 4 == 0:  # extremes: subnormals, the largest finite values, negative zero
            a[:, :5] = rng.choice([5e-324, -5e-324, 1.7e308, -1.7e308, -0.0], (rows, 5))
        arrays.append(a)
    sent = [pickle.loads(pickle.dumps(ObStat.from_observations(a))) for a in arrays]
    plain = [ObStat(s.sum, s.sumsq, s.count) for s in sent]  # unpacked: Python integers
    base = ObStat.initial(40)
    one_by_one = base
    for s in plain:
        one_by_one = one_by_one + s
    fresh = [pickle.loads(pickle.dumps(ObStat.from_observations(a))) for a in arrays]
    mixed = [None, *(p if k % 3 else f for k, (p, f) in enumerate(zip(plain, fresh, strict=True)))]
    assert merge(base, fresh) == one_by_one == merge(base, mixed)
    assert base + ObStat.from_observations(np.concatenate(arrays)) == one_by_one
    assert len(pickle.dumps(ObStat.from_observations(arrays[1]))) < len(pickle.dumps(plain[1])) / 3
    assert hash(fresh[0]) == hash(plain[0]) and repr(fresh[0]) == repr(plain[0])
    with pytest.raises(AttributeError):
        fresh[0].count = 0  # type: ignore[misc]


def test_the_float64_action_is_the_float32_forward_widened() -> None:
    """``Forward.float64`` (a linear policy's fused call, what run_episode takes) against the
    float32 forward cast to float64, for linear, hidden-layer and binned policies."""
    from es_atari.blocks.mlp import MLP

    rng = np.random.default_rng(5)
    for ob_dim, ac_dim, hidden, bins in ((348, 17, (), None), (11, 3, (8,), None), (5, 2, (), 10)):
        policy = MLP.for_env(ob_dim, -np.ones(ac_dim), np.ones(ac_dim), bins, hidden)
        for _ in range(10):
            theta = (0.3 * rng.standard_normal(policy.num_params)).astype(np.float32)
            mean = rng.standard_normal(ob_dim).astype(np.float32)
            norm = ObNorm(mean, (rng.random(ob_dim) + 0.1).astype(np.float32))
            act = policy.forward(policy.unflatten(theta), norm)
            for _ in range(5):
                ob = 10 * rng.standard_normal(ob_dim)
                assert act.float64(ob).tobytes() == act(ob).astype(np.float64).tobytes()
