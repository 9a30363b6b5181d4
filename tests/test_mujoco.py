"""The MuJoCo pieces: action bins, exact observation statistics, the MLP and rollouts."""

from __future__ import annotations

import json
from itertools import pairwise

import numpy as np
import pytest

from es_atari.blocks.mlp import MLP, MLPSpec, bin_values, layout, num_params, parse_ac_bins
from es_atari.blocks.obstat import ObNorm, ObStat, merge

# --- action bins -------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("low", "high"),
    [([-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]), ([-3.0], [3.0]), ([-0.4, 0.0], [0.4, 2.5])],
)
def test_bins_are_ten_evenly_spaced_values_with_both_bounds(low, high):
    table = bin_values(np.array(low), np.array(high), 10)
    assert table.shape == (len(low), 10)
    assert table.dtype == np.float32
    np.testing.assert_array_equal(table[:, 0], np.float32(low))  # exactly the bounds
    np.testing.assert_array_equal(table[:, -1], np.float32(high))
    step = (np.array(high) - np.array(low)) / 9
    gaps = np.diff(table.astype(np.float64), axis=1)
    np.testing.assert_allclose(gaps, step[:, None] * np.ones(9), rtol=1e-6, atol=1e-6)
    # the reference's formula: 1 / (K - 1) * j * (high - low) + low
    j = np.arange(10)
    ref = j[None, :] / 9.0 * (np.array(high) - np.array(low))[:, None] + np.array(low)[:, None]
    np.testing.assert_allclose(table, ref, rtol=0, atol=1e-6)


def _binned_policy(choice: list[int]) -> tuple[MLP, np.ndarray]:
    """A Hopper-sized binned MLP whose output bias forces bin ``choice[a]`` in dimension a."""
    mlp = MLP.for_env(11, -np.ones(3), np.ones(3), "uniform:10")
    theta = mlp.init(0)
    out_w, out_b = mlp.layers[-2], mlp.layers[-1]
    theta[out_w.offset : out_w.offset + out_w.size] = 0.0
    bias = np.zeros(out_b.size, np.float32)
    for a, j in enumerate(choice):
        bias[a * 10 + j] = 1.0  # logits are (ac_dim, K), row-major: dimension a, bin j
    theta[out_b.offset : out_b.offset + out_b.size] = bias
    return mlp, theta


def test_binned_policy_reaches_both_ends_of_the_action_range_exactly():
    for choice, want in [([0, 0, 0], [-1, -1, -1]), ([9, 9, 9], [1, 1, 1]), ([0, 9, 4], None)]:
        mlp, theta = _binned_policy(choice)
        a = mlp.act(mlp.unflatten(theta), np.zeros(11), ObNorm.identity(11))
        assert a.dtype == np.float32
        if want is not None:
            np.testing.assert_array_equal(a, np.float32(want))
        else:
            assert a[0] == -1.0 and a[1] == 1.0
            assert a[2] == pytest.approx(-1 + 4 * 2 / 9, abs=1e-7)


def test_ac_bins_strings_follow_the_reference():
    assert parse_ac_bins("continuous:") is None
    assert parse_ac_bins("uniform:10") == 10
    with pytest.raises(ValueError):
        parse_ac_bins("custom:-1,0,1")
    with pytest.raises(ValueError):
        parse_ac_bins("uniform:1")


# --- observation statistics --------------------------------------------------------------------


def _awkward_observations(rng: np.random.Generator, n: int, dim: int) -> np.ndarray:
    """Values over 20 orders of magnitude, both signs: float sums of them depend on order."""
    mag = 10.0 ** rng.uniform(-12, 8, size=(n, dim))
    return mag * rng.choice([-1.0, 1.0], size=(n, dim))


def test_merged_partial_statistics_equal_one_accumulator_exactly():
    rng = np.random.default_rng(0)
    obs = _awkward_observations(rng, 400, 5)
    whole = ObStat.initial(5) + ObStat.from_observations(obs)
    cuts = [0, 1, 37, 38, 150, 299, 400]  # uneven partials, one of a single row
    parts = [ObStat.from_observations(obs[a:b]) for a, b in pairwise(cuts)]
    in_order = merge(ObStat.initial(5), parts)
    reversed_ = merge(ObStat.initial(5), reversed(parts))
    grouped = merge(ObStat.initial(5), [parts[0] + parts[1] + parts[2], None, parts[3] + parts[4]])
    grouped = merge(grouped, [parts[5]])
    assert in_order == whole and reversed_ == whole and grouped == whole
    for s in (in_order, reversed_, grouped):
        assert s.mean().tobytes() == whole.mean().tobytes()
        assert s.std().tobytes() == whole.std().tobytes()
    # plain float64 summation really is order-dependent on this data (why the sums are exact)
    assert obs.sum(axis=0).tobytes() != obs[::-1].cumsum(axis=0)[-1].tobytes()


def test_obstat_matches_the_reference_formulas():
    rng = np.random.default_rng(1)
    obs = rng.normal(loc=[0.0, 3.0, -2.0], scale=[1.0, 0.05, 10.0], size=(1000, 3))
    st = ObStat.initial(3) + ObStat.from_observations(obs)
    count = 1000 + 1e-2
    mean = obs.sum(0) / count
    var = (obs**2).sum(0) / count + 1e-2 / count - mean**2  # sumsq starts at eps too
    np.testing.assert_allclose(st.mean(), mean, rtol=1e-6)
    np.testing.assert_allclose(st.std(), np.sqrt(np.maximum(var, 1e-2)), rtol=1e-6)
    assert st.std()[1] == np.float32(0.1)  # variance 0.0025 is floored at 1e-2
    assert st.mean().dtype == np.float32 and st.std().dtype == np.float32
    assert st.n == pytest.approx(count)


def test_initial_statistic_is_the_identity_normalisation():
    st = ObStat.initial(4)
    np.testing.assert_array_equal(st.mean(), np.zeros(4, np.float32))
    np.testing.assert_array_equal(st.std(), np.ones(4, np.float32))
    assert ObStat.zeros(4) + st == st
    with pytest.raises(ValueError):
        ObStat.zeros(4).mean()


def test_obstat_round_trips_through_json():
    st = ObStat.initial(2) + ObStat.from_observations(np.array([[1e-300, -2.5], [3.0, 1e300]]))
    back = ObStat.from_dict(json.loads(json.dumps(st.to_dict())))
    assert back == st
    with pytest.raises(ValueError):
        ObStat.from_observations(np.array([[np.inf, 0.0]]))


# --- the MLP -----------------------------------------------------------------------------------


def test_hopper_parameter_count_and_layout():
    spec = MLPSpec(11, 3, (-1.0,) * 3, (1.0,) * 3, (64, 64), ac_bins=10)
    # (11 + 1) * 64 + (64 + 1) * 64 + (64 + 1) * 30: 30 logits = 3 dimensions x 10 bins
    assert num_params(spec) == 768 + 4160 + 1950 == 6878
    names = [(layer.name, layer.shape) for layer in layout(spec)]
    assert names == [
        ("l0/w", (11, 64)),
        ("l0/b", (64,)),
        ("l1/w", (64, 64)),
        ("l1/b", (64,)),
        ("out/w", (64, 30)),
        ("out/b", (30,)),
    ]
    continuous = MLPSpec(11, 3, (-1.0,) * 3, (1.0,) * 3)
    assert num_params(continuous) == 768 + 4160 + 195


def test_normc_init_is_seeded_and_scaled():
    mlp = MLP.for_env(17, -np.ones(6), np.ones(6))
    a, b, c = mlp.init(3), mlp.init(3), mlp.init(4)
    assert a.dtype == np.float32 and a.shape == (mlp.num_params,)
    assert a.tobytes() == b.tobytes() and a.tobytes() != c.tobytes()
    p = mlp.unflatten(a)
    for w, want in zip(p.weights, (1.0, 1.0, 0.01), strict=True):
        np.testing.assert_allclose(np.linalg.norm(w.astype(np.float64), axis=0), want, rtol=1e-6)
    assert all(not bias.any() for bias in p.biases)


def _sequential_forward(mlp: MLP, theta: np.ndarray, ob: np.ndarray, norm: ObNorm) -> np.ndarray:
    """The continuous forward written out with scalar float32 accumulation, in index order."""
    x = np.clip((ob.astype(np.float32) - norm.mean) / norm.std, np.float32(-5), np.float32(5))
    p = mlp.unflatten(theta)
    for i, (w, b) in enumerate(zip(p.weights, p.biases, strict=True)):
        acc = np.zeros(w.shape[1], np.float32)
        for j in range(w.shape[0]):
            acc = acc + x[j] * w[j]
        x = acc + b
        if i < len(p.weights) - 1:
            x = np.tanh(x)
    return x


def _inputs(mlp: MLP, seed: int) -> tuple[np.ndarray, ObNorm, np.ndarray]:
    """A theta far from its init, a normalisation, and observations (some clipped, one NaN)."""
    rng = np.random.default_rng(seed)
    theta = mlp.init(1) + rng.normal(0, 0.5, mlp.num_params).astype(np.float32)
    dim = mlp.spec.ob_dim
    norm = ObNorm(
        rng.normal(size=dim).astype(np.float32), rng.uniform(0.5, 2, dim).astype(np.float32)
    )
    obs = rng.normal(0, 4, size=(200, dim))
    obs[0, 3] = np.nan
    return theta, norm, obs


# (17, 6): HalfCheetah's sizes; (11, 1): one output unit, where numpy.einsum (the forward before
# 2026-12-17) sums in SIMD partial sums instead of index order.
@pytest.mark.parametrize(("ob_dim", "ac_dim"), [(17, 6), (11, 1)])
def test_forward_is_bit_exact_against_an_explicit_loop(ob_dim, ac_dim):
    mlp = MLP.for_env(ob_dim, -np.ones(ac_dim), np.ones(ac_dim))
    theta, norm, obs = _inputs(mlp, 7)
    params = mlp.unflatten(theta)
    for ob in obs:
        got = mlp.act(params, ob, norm)
        assert got.tobytes() == _sequential_forward(mlp, theta, ob, norm).tobytes()
    batch = mlp.act(params, obs, norm)
    assert batch.tobytes() == np.stack([mlp.act(params, ob, norm) for ob in obs]).tobytes()


def test_binned_actions_are_the_first_argmax_bin_of_the_explicit_logits():
    mlp = MLP.for_env(11, -np.ones(3), np.ones(3), "uniform:10")
    theta, norm, obs = _inputs(mlp, 3)
    forward, bins = mlp.forward(mlp.unflatten(theta), norm), mlp.bins
    assert bins is not None
    for ob in obs:
        logits = _sequential_forward(mlp, theta, ob, norm).reshape(3, 10)
        expected = bins[np.arange(3), logits.argmax(axis=1)]  # first max, or first NaN
        assert forward(ob).tobytes() == expected.tobytes()
    with pytest.raises(ValueError, match="float32"):
        mlp.forward(mlp.unflatten(theta), ObNorm(np.zeros(11), np.ones(11)))


def test_observations_are_clipped_at_five_standard_deviations():
    mlp = MLP.for_env(3, -np.ones(1), np.ones(1))
    params = mlp.unflatten(mlp.init(0))
    norm = ObNorm.identity(3)
    far = mlp.act(params, np.array([100.0, -100.0, 6.0]), norm)
    at_clip = mlp.act(params, np.array([5.0, -5.0, 5.0]), norm)
    assert far.tobytes() == at_clip.tobytes()


# --- env wrapper and rollouts (need gymnasium[mujoco]) -----------------------------------------


@pytest.fixture(scope="module")
def hopper():
    pytest.importorskip("mujoco")
    from es_atari.mujoco.env import task_env

    env = task_env("Hopper")
    yield env
    env.close()


def test_hopper_env_and_policy_sizes(hopper):
    from es_atari.mujoco.env import task_policy

    assert (hopper.ob_dim, hopper.ac_dim, hopper.max_episode_steps) == (11, 3, 1000)
    policy = task_policy(hopper)
    assert policy.spec.ac_bins == 10 and policy.num_params == 6878
    bins = policy.bins
    assert bins is not None
    np.testing.assert_array_equal(bins[:, 0], hopper.ac_low.astype(np.float32))
    np.testing.assert_array_equal(bins[:, -1], hopper.ac_high.astype(np.float32))


def test_short_rollout_is_deterministic_given_seeds(hopper):
    from es_atari.mujoco.env import run_episode, task_policy

    policy = task_policy(hopper)
    theta = policy.init(0)
    norm = ObStat.initial(hopper.ob_dim)

    def once(seed: int):
        rng = np.random.default_rng(seed)
        return run_episode(hopper, policy, theta, norm, rng, 0.01, 40, record_prob=1.0)

    a, b, c = once(11), once(11), once(12)
    assert (a.ret, a.steps, a.terminated) == (b.ret, b.steps, b.terminated)
    assert a.obstat == b.obstat and a.obstat is not None
    assert 1 <= a.steps <= 40
    assert a.obstat.n == a.steps  # the observations the policy saw: reset one + steps - 1
    assert (a.ret, a.obstat) != (c.ret, c.obstat)


def test_timesteps_are_counted_exactly_and_the_cap_holds(hopper):
    from es_atari.mujoco.env import run_episode, task_policy

    policy = task_policy(hopper)
    theta = policy.init(1)
    before = hopper.total_steps
    rng = np.random.default_rng(0)
    norm = ObNorm.identity(11)
    results = [run_episode(hopper, policy, theta, norm, rng, 0.01, 5) for _ in range(3)]
    assert all(r.steps <= 5 for r in results)
    assert hopper.total_steps - before == sum(r.steps for r in results)
    assert all(r.obstat is None for r in results)  # record_prob 0: nothing recorded
    hopper.reset(0)
    done, n = False, 0
    while not done:
        _, _, done = hopper.step(np.zeros(3))
        n += 1
    assert n == hopper.steps and (hopper.terminated or n == hopper.max_episode_steps)
    with pytest.raises(RuntimeError):
        hopper.step(np.zeros(3))


def test_every_task_builds(tmp_path, monkeypatch):
    pytest.importorskip("mujoco")
    monkeypatch.chdir(tmp_path)  # HalfCheetah's settotalmass warning goes to ./MUJOCO_LOG.TXT
    from es_atari.mujoco.env import task_env, task_policy
    from es_atari.mujoco.tasks import TASKS

    sizes = {}
    for name in TASKS:
        with task_env(name) as env:
            sizes[name] = (env.ob_dim, env.ac_dim, task_policy(env).num_params)
    assert sizes == {
        "HalfCheetah": (17, 6, 5702),
        "Hopper": (11, 3, 6878),
        "Humanoid": (348, 17, 27601),  # 348 observations in v5 (376 in gym's v1)
        "InvertedDoublePendulum": (9, 1, 4865),  # 9 observations in v5 (11 in gym's v1)
        "InvertedPendulum": (4, 1, 4545),
        "Swimmer": (8, 2, 6036),
        "Walker2d": (17, 6, 5702),
    }


def test_the_mujoco_benchmark_refuses_an_unknown_task_in_one_line(tmp_path):
    from tests.conftest import python_m

    out = python_m("es_atari.bench_mujoco", "--task", "Hoper", "--out", str(tmp_path / "b.json"))
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert out.stderr.strip() == (
        "error: --task 'Hoper' is invalid; valid: HalfCheetah, Hopper, Humanoid, "
        "InvertedDoublePendulum, InvertedPendulum, Swimmer, Walker2d"
    )
    assert not (tmp_path / "b.json").exists()


def test_the_task_table_holds_every_tasks_sizes_and_bounds():
    """The driver sizes theta, the statistics and run.json from es_atari/mujoco/tasks.py alone;
    the table must be what gymnasium's -v5 envs say."""
    from es_atari.mujoco.env import MujocoEnv
    from es_atari.mujoco.tasks import TASKS

    for t in TASKS.values():
        with MujocoEnv(t.env_id) as env:
            sizes = (env.ob_dim, env.ac_dim, env.max_episode_steps)
            assert (t.ob_dim, t.ac_dim, t.max_episode_steps) == sizes, t.name
            assert np.array_equal(t.ac_low, env.ac_low) and np.array_equal(t.ac_high, env.ac_high)
