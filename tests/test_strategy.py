from __future__ import annotations

import math

import numpy as np
import pytest

from es_atari.core import strategy
from es_atari.core.strategy import EpisodeCapParams, ESParams


class ArrayNoise:
    def __init__(self, values):
        self.values = values

    def get(self, index, dim):
        return self.values[index : index + dim]


def params(**kw) -> ESParams:
    base = dict(
        population=8,
        sigma=0.1,
        learning_rate=0.01,
        beta1=0.9,
        beta2=0.999,
        adam_epsilon=1e-8,
        l2=0.0,
        rank_ties="average",
        seed=0,
    )
    base.update(kw)
    return ESParams(**base)


def test_centered_ranks_values_and_ties():
    x = np.array([[3.0, -1.0], [10.0, 0.5]])
    np.testing.assert_allclose(strategy.centered_ranks(x), [[1 / 6, -0.5], [0.5, -1 / 6]])
    tied = np.array([-21.0, -21.0, -20.0, -21.0])
    avg = strategy.centered_ranks(tied, "average")
    np.testing.assert_allclose(avg, [-1 / 6, -1 / 6, 0.5, -1 / 6])  # ranks 1,1,3,1 of 0..3
    ordinal = strategy.centered_ranks(tied, "ordinal")
    np.testing.assert_allclose(sorted(ordinal), [-0.5, -1 / 6, 1 / 6, 0.5])
    assert ordinal[2] == 0.5
    with pytest.raises(ValueError, match="rank_ties"):
        strategy.centered_ranks(tied, "dense")


def test_weighted_sum_is_exact_and_block_independent():
    rng = np.random.default_rng(0)
    noise = ArrayNoise(rng.standard_normal(10_000).astype(np.float32))
    idx = rng.integers(0, 9_000, size=50)
    w = rng.standard_normal(50)
    dense = sum(
        np.float64(wi) * noise.get(i, 1000).astype(np.float64) for wi, i in zip(w, idx, strict=True)
    )
    a = strategy.weighted_noise_sum(w, idx, noise, 1000, block=1 << 16)
    b = strategy.weighted_noise_sum(w, idx, noise, 1000, block=37)
    np.testing.assert_array_equal(a, b)  # same bits whatever the block size
    np.testing.assert_allclose(a, dense, rtol=1e-5, atol=1e-5)


def test_gradient_estimate_points_along_a_known_gradient():
    """F(x) = c . x has gradient c; the rank-based estimate must point along it."""
    dim, pairs = 20, 2000
    rng = np.random.default_rng(1)
    noise = ArrayNoise(rng.standard_normal(200_000).astype(np.float32))
    c = rng.standard_normal(dim)
    p = params(population=2 * pairs)
    theta = np.zeros(dim, np.float32)
    idx = strategy.ask(p, 0, 200_000, dim)
    returns = np.array(
        [
            [c @ (theta + p.sigma * noise.get(i, dim)), c @ (theta - p.sigma * noise.get(i, dim))]
            for i in idx
        ]
    )
    g = strategy.estimate_gradient(returns, idx, noise, dim, p)
    cosine = g @ c / (np.linalg.norm(g) * np.linalg.norm(c))
    assert cosine > 0.95
    # Magnitude: with u = c.eps/|c| ~ N(0, 1), the centered ranks of the pair are about
    # Phi(u) - 1/2 and 1/2 - Phi(u), so g ~ (1/2) E[(2 Phi(u) - 1) eps] = E[u Phi(u)] c/|c|
    # = E[phi(u)] c/|c| = c / (|c| 2 sqrt(pi)).
    assert np.linalg.norm(g) == pytest.approx(1 / (2 * math.sqrt(math.pi)), rel=0.1)


def test_adam_matches_hand_computation():
    p = params(learning_rate=0.1, beta1=0.9, beta2=0.99, adam_epsilon=1e-3)
    adam = strategy.init_state(np.zeros(2, np.float32)).adam
    grads = [np.array([1.0, -2.0], np.float32), np.array([0.5, 0.5], np.float32)]
    m = v = np.zeros(2)
    for t, grad in enumerate(grads, start=1):
        step, adam = strategy.adam_step(adam, grad, p)
        m = 0.9 * m + 0.1 * grad
        v = 0.99 * v + 0.01 * grad.astype(np.float64) ** 2
        a = 0.1 * math.sqrt(1 - 0.99**t) / (1 - 0.9**t)
        np.testing.assert_allclose(step, -a * m / (np.sqrt(v) + 1e-3), rtol=1e-6)
        assert adam.t == t
    # first step by hand: m = [0.1, -0.2], v = [0.01, 0.04], a = 0.1 * sqrt(0.01) / 0.1 = 0.1
    first, _ = strategy.adam_step(strategy.init_state(np.zeros(2, np.float32)).adam, grads[0], p)
    np.testing.assert_allclose(first, [-0.1 * 0.1 / 0.101, 0.1 * 0.2 / 0.201], rtol=1e-6)


def test_tell_applies_adam_to_minus_g_plus_l2_theta():
    rng = np.random.default_rng(2)
    noise = ArrayNoise(rng.standard_normal(5_000).astype(np.float32))
    p = params(l2=0.005)
    state = strategy.init_state(rng.standard_normal(100).astype(np.float32))
    idx = strategy.ask(p, state.generation, 5_000, 100)
    returns = rng.standard_normal((4, 2))
    new, info = strategy.tell(state, p, noise, idx, returns)
    g = strategy.estimate_gradient(returns, idx, noise, 100, p)
    step, _ = strategy.adam_step(state.adam, -g + np.float32(0.005) * state.theta, p)
    np.testing.assert_array_equal(new.theta, state.theta + step)
    assert new.generation == 1 and new.adam.t == 1
    assert info.theta_sha256 == strategy.sha256_of(new.theta)
    assert info.update_norm == pytest.approx(float(np.linalg.norm(step)), rel=1e-6)


def test_ask_is_a_function_of_seed_and_generation():
    p = params(population=10)
    a, b = strategy.ask(p, 0, 1000, 10), strategy.ask(p, 0, 1000, 10)
    np.testing.assert_array_equal(a, b)
    assert a.shape == (5,) and a.max() <= 990
    assert not np.array_equal(a, strategy.ask(p, 1, 1000, 10))


def test_es_climbs_a_smooth_objective():
    dim = 50
    rng = np.random.default_rng(3)
    noise = ArrayNoise(rng.standard_normal(100_000).astype(np.float32))
    target = rng.standard_normal(dim).astype(np.float32)
    p = params(population=40, sigma=0.05, learning_rate=0.05)
    state = strategy.init_state(np.zeros(dim, np.float32))
    start = np.linalg.norm(target)
    for _ in range(150):
        idx = strategy.ask(p, state.generation, noise.values.size, dim)
        returns = np.array(
            [
                [
                    -np.sum((state.theta + s * p.sigma * noise.get(i, dim) - target) ** 2)
                    for s in (1, -1)
                ]
                for i in idx
            ]
        )
        state, _ = strategy.tell(state, p, noise, idx, returns)
    assert np.linalg.norm(state.theta - target) < 0.2 * start


def test_episode_cap_rules():
    fixed = EpisodeCapParams("fixed", 5000, 2.0, 100, 27000)
    assert strategy.next_episode_cap(5000, np.array([10, 20]), fixed) == 5000
    adaptive = EpisodeCapParams("adaptive", 5000, 2.0, 100, 27000)
    assert strategy.next_episode_cap(5000, np.array([1000, 1501]), adaptive) == 2501
    assert strategy.next_episode_cap(5000, np.array([10, 20]), adaptive) == 100
    assert strategy.next_episode_cap(5000, np.array([20000, 20000]), adaptive) == 27000
