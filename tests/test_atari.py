"""The preprocessing, checked against a hand-rolled ALE loop and against gymnasium's own."""

from __future__ import annotations

import cv2
import gymnasium as gym
import numpy as np
import pytest

from es_atari.atari.env import AtariEnv, Preprocessing


class HandRolled:
    """The Mnih preprocessing written out plainly on gymnasium's frameskip=1 env."""

    def __init__(self, ale_id: str, seed: int = 0) -> None:
        self.env = gym.make(
            ale_id, frameskip=1, repeat_action_probability=0.0, obs_type="grayscale"
        )
        self.env.reset(seed=seed)
        self.meanings = self.env.unwrapped.get_action_meanings()
        self.frames: list[np.ndarray] = []  # every raw grayscale frame of the episode

    def reset(self, noops: int) -> tuple[np.ndarray, float]:
        first, _ = self.env.reset()
        self.frames = [first]
        for _ in range(noops):
            frame, *_ = self.env.step(0)
            self.frames.append(frame)
        self.stack = [self._resize(self.frames[-1])] * 4
        reward = 0.0
        if "FIRE" in self.meanings:
            _, reward, _ = self.step(self.meanings.index("FIRE"))
        return np.stack(self.stack), reward

    def step(self, action: int) -> tuple[np.ndarray, float, bool]:
        reward, done, last_two = 0.0, False, []
        for _ in range(4):
            frame, r, terminated, _, _ = self.env.step(action)
            self.frames.append(frame)
            reward += r
            last_two = [*last_two[-1:], frame]
            if terminated:
                done = True
                break
        pooled = np.maximum(last_two[0], last_two[-1])
        self.stack = [*self.stack[1:], self._resize(pooled)]
        return np.stack(self.stack), reward, done

    @staticmethod
    def _resize(frame: np.ndarray) -> np.ndarray:
        return cv2.resize(frame, (84, 84), interpolation=cv2.INTER_AREA)


@pytest.mark.parametrize("ale_id, noops", [("ALE/Pong-v5", 7), ("ALE/Breakout-v5", 30)])
def test_matches_hand_rolled_loop(ale_id, noops):
    ours = AtariEnv(ale_id, Preprocessing())
    ref = HandRolled(ale_id)
    rng = np.random.default_rng(1)
    obs = ours.reset(noops)
    ref_obs, ref_reward = ref.reset(noops)
    np.testing.assert_array_equal(obs, ref_obs)
    fire = 4 if "FIRE" in ref.meanings else 0
    assert ours.episode_frames == noops + fire == len(ref.frames) - 1
    total = ref_reward
    for _ in range(400):
        action = int(rng.integers(ours.n_actions))
        obs, reward, done = ours.step(action)
        ref_obs, ref_r, ref_done = ref.step(action)
        total += ref_r
        np.testing.assert_array_equal(obs, ref_obs)
        assert reward == ref_r and done == ref_done
        if done:
            break
    assert ours.episode_frames == len(ref.frames) - 1  # every emulated frame counted
    assert ours.episode_return == total
    assert ours.episode_steps == _ + 1


def test_matches_gymnasium_atari_preprocessing():
    """Without no-ops and FIRE, ours is gymnasium's AtariPreprocessing + FrameStackObservation."""
    base = gym.make("ALE/Breakout-v5", frameskip=1, repeat_action_probability=0.0)
    ref = gym.wrappers.FrameStackObservation(
        gym.wrappers.AtariPreprocessing(base, noop_max=0, frame_skip=4, screen_size=84), 4
    )
    ref_obs, _ = ref.reset(seed=0)
    ours = AtariEnv("ALE/Breakout-v5", Preprocessing(fire_reset=False))
    obs = ours.reset(0)
    np.testing.assert_array_equal(obs, ref_obs)
    rng = np.random.default_rng(2)
    for _ in range(300):
        action = int(rng.integers(4))
        obs, reward, done = ours.step(action)
        ref_obs, ref_reward, terminated, _, _ = ref.step(action)
        np.testing.assert_array_equal(obs, ref_obs)
        assert reward == ref_reward and done == terminated
        if done:
            break


def test_observation_is_max_of_last_two_frames():
    """Space Invaders flickers: the max-pooled frame differs from the last raw frame."""
    env = AtariEnv("ALE/SpaceInvaders-v5", Preprocessing())
    env.reset(1)
    differs = 0
    for _ in range(100):
        obs, _, _ = env.step(0)
        np.testing.assert_array_equal(obs[-1], HandRolled._resize(np.maximum(*env._raw)))
        differs += not np.array_equal(obs[-1], HandRolled._resize(env._raw[0]))
    assert differs >= 5  # 9 of 100 steps with ale-py 0.12.1


def test_raw_rewards_and_no_end_on_life_loss():
    env = AtariEnv("ALE/SpaceInvaders-v5", Preprocessing())
    env.reset(3)
    lives0, rewards, done = env.ale.lives(), [], False
    rng = np.random.default_rng(0)
    while not done and env.ale.lives() == lives0:
        _, r, done = env.step(int(rng.integers(env.n_actions)))
        rewards.append(r)
    assert max(rewards) > 1  # Space Invaders scores 5..30 per alien: nothing clipped
    assert env.ale.lives() < lives0 and not done  # a lost life does not end the episode


def test_episode_depends_only_on_noops_and_actions():
    """Sticky actions off: an episode replays exactly whatever ran on the emulator before."""

    def play(env, noops):
        obs = env.reset(noops)
        out = [obs.copy()]
        for a in [2, 3, 2, 2, 3, 1] * 20:
            obs, _, _ = env.step(a)
            out.append(obs.copy())
        return np.stack(out), env.episode_return, env.episode_frames

    env_a = AtariEnv("ALE/Pong-v5", Preprocessing(), seed=0)
    play(env_a, 30)  # some history
    first = play(env_a, 12)
    second = play(AtariEnv("ALE/Pong-v5", Preprocessing(), seed=5), 12)
    np.testing.assert_array_equal(first[0], second[0])
    assert first[1:] == second[1:]
    assert first[2] == 12 + 4 + 120 * 4


@pytest.mark.parametrize("cap", [100, 200_000])
def test_ale_frame_cap_is_ours(cap):
    # ALE ends episodes at its own cap (108,000 frames in v5) and reports it as a game over;
    # with it equal to ours, an episode is never cut short of our cap nor counted as terminated
    env = AtariEnv("ALE/Pong-v5", Preprocessing(max_episode_frames=cap))
    assert env.ale.getInt("max_num_frames_per_episode") == cap


def test_frame_cap_truncates():
    # ALE's cap is 100 as well (above), so this is the 108,000-frame evaluation cap in small:
    # the episode must end truncated, not terminated
    env = AtariEnv("ALE/Pong-v5", Preprocessing(max_episode_frames=100))
    env.reset(10)
    done, steps = False, 0
    while not done:
        _, _, done = env.step(0)
        steps += 1
    assert env.truncated and not env.terminated
    assert env.episode_frames == 100  # 10 no-ops, 4 of FIRE, 21 full steps and 2 frames of one more
    assert steps == 22
