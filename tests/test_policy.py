from __future__ import annotations

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from es_atari.atari.env import AtariEnv, Preprocessing
from es_atari.atari.policy import AtariPolicy
from es_atari.atari.rollout import collect_reference_batch


@pytest.fixture(scope="module")
def frames() -> np.ndarray:
    """Real Pong observations: 128 for the VBN batch, 32 more to act on."""
    env = AtariEnv("ALE/Pong-v5", Preprocessing())
    batch, _ = collect_reference_batch(env, 160, 0.2, np.random.default_rng(0), 30)
    return batch


@pytest.fixture(scope="module")
def policy(frames) -> AtariPolicy:
    p = AtariPolicy(6)
    p.set_reference_batch(frames[:128])
    return p


def test_parameter_counts():
    assert AtariPolicy(6).num_params == 1_005_670  # SAME padding, as documented
    assert AtariPolicy(18).num_params == 1_008_754
    assert AtariPolicy(6, padding="valid").num_params == 677_990
    sizes = {s.name: s.shape for s in AtariPolicy(6).layout}
    assert sizes["fc.weight"] == (256, 32 * 11 * 11)


def test_init_is_seeded_and_unflatten_is_a_view():
    p = AtariPolicy(6)
    a, b, c = p.init_theta(0), p.init_theta(0), p.init_theta(1)
    assert a.dtype == np.float32 and a.shape == (p.num_params,)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    w = p.unflatten(a)
    a[0] = 123.0
    assert w["conv1.weight"].flatten()[0].item() == 123.0
    assert torch.all(w["vbn2.gamma"] == 1) and torch.all(w["out.bias"] == 0)


def test_vbn_stats_are_the_reference_batch_moments(policy, frames):
    theta = policy.init_theta(3)
    stats = policy.vbn_stats(theta)
    w = policy.unflatten(theta)
    x = torch.from_numpy(frames[:128].astype(np.float32) / 255.0)
    h = F.conv2d(F.pad(x, (2, 2, 2, 2)), w["conv1.weight"], stride=4)
    torch.testing.assert_close(stats.means[0], h.mean(dim=(0, 2, 3)))
    torch.testing.assert_close(stats.variances[0], h.var(dim=(0, 2, 3), unbiased=False))


def test_vbn_stats_do_not_depend_on_the_observation_but_on_theta(policy, frames):
    theta = policy.init_theta(0)
    stats = policy.vbn_stats(theta)
    one = policy.logits(theta, frames[128:129], stats)
    many = policy.logits(theta, frames[128:160], stats)
    # Batch-independent: normalising by the batch's own statistics would give one frame zero
    # variance. What is left is float32 rounding, which differs with the batch size in some
    # CPUs' convolution kernels (1.6e-5 relative seen on an AMD EPYC).
    np.testing.assert_allclose(one[0], many[0], rtol=1e-4, atol=1e-5)
    again = policy.vbn_stats(theta)  # acting changed nothing
    for a, b in zip(stats.means + stats.variances, again.means + again.variances, strict=True):
        torch.testing.assert_close(a, b, rtol=0, atol=0)
    other = policy.vbn_stats(
        theta + 0.02 * np.random.default_rng(0).standard_normal(theta.size).astype(np.float32)
    )
    for a, b in zip(stats.means, other.means, strict=True):
        assert not torch.allclose(a, b)
    # and the statistics normalise: the reference batch's own conv1 output is zero-mean
    w = policy.unflatten(theta)
    x = torch.from_numpy(frames[:128].astype(np.float32) / 255.0)
    h = F.conv2d(F.pad(x, (2, 2, 2, 2)), w["conv1.weight"], stride=4)
    z = (h - stats.means[0].view(1, -1, 1, 1)) / torch.sqrt(
        stats.variances[0].view(1, -1, 1, 1) + 1e-3
    )
    assert z.mean(dim=(0, 2, 3)).abs().max() < 1e-4


def test_folded_policy_matches_unfolded_on_real_frames(policy, frames):
    for seed in range(3):
        theta = policy.init_theta(seed)
        theta = theta + 0.02 * np.random.default_rng(seed).standard_normal(theta.size).astype(
            np.float32
        )
        reference = policy.logits(theta, frames[128:], policy.vbn_stats(theta))
        frozen = policy.freeze(theta)
        np.testing.assert_allclose(frozen.logits(frames[128:]), reference, rtol=1e-4, atol=1e-4)
        actions = [frozen.act(obs) for obs in frames[128:]]
        assert actions == list(reference.argmax(axis=1))


def test_greedy_actions_vary_with_the_screen(policy, frames):
    """VBN's purpose: a randomly initialised net does not play one action whatever it sees."""
    actions = {policy.freeze(policy.init_theta(0)).act(obs) for obs in frames}
    assert len(actions) > 1


@pytest.mark.parametrize("ale_id", ["ALE/Pong-v5", "ALE/Seaquest-v5"])
def test_incremental_forward_matches_unfolded_on_real_trajectories(ale_id):
    """The numba delta forward (and the torch folded one) against the unfolded network, on a
    played trajectory: the incremental path, its refreshes and an episode reset."""
    env = AtariEnv(ale_id, Preprocessing())
    policy = AtariPolicy(env.n_actions)
    batch, _ = collect_reference_batch(env, 128, 0.05, np.random.default_rng(0), 30)
    policy.set_reference_batch(batch)
    rng = np.random.default_rng(1)
    theta = policy.init_theta(0)
    theta = theta + 0.02 * rng.standard_normal(theta.size).astype(np.float32)
    frames = []
    for noops in (5, 17):  # two episodes back to back: the second starts with a fresh stack
        obs = env.reset(noops)
        frames.append(obs.copy())
        for _ in range(350):
            obs, _, done = env.step(int(rng.integers(env.n_actions)))
            frames.append(obs.copy())
            if done:
                break
    frames = np.stack(frames)
    reference = policy.logits(theta, frames, policy.vbn_stats(theta))
    for forward in ("numba", "torch"):
        frozen = policy.freeze(theta, forward, refresh_every=64)
        logits = frozen.logits(frames)
        np.testing.assert_allclose(logits, reference, rtol=1e-3, atol=5e-4)
        assert (logits.argmax(axis=1) == reference.argmax(axis=1)).mean() >= 0.99
    # and the incremental path really ran: a refresh at every step gives the same actions
    dense = policy.freeze(theta, "numba", refresh_every=1).logits(frames)
    np.testing.assert_allclose(dense, reference, rtol=1e-3, atol=5e-4)
