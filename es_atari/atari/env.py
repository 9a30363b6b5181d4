"""The Atari environment: ALE plus the Mnih et al. (2015, 2016) preprocessing, done by hand.

What one agent step is (Mnih et al. 2015, "Human-level control through deep reinforcement
learning", Methods, "Preprocessing"; the paper, §4: "the same preprocessing ... used by Mnih et
al. [2016]"):
  * the ROM is loaded through gymnasium with frameskip=1, sticky actions 0 and the minimal action
    set; nothing else from gymnasium runs per step (``ALE/<Game>-v5`` defaults to a frame skip of 4
    and sticky actions 0.25: both are switched off here, and we skip frames ourselves);
  * the chosen action is repeated ``frame_skip`` (4) times, rewards are summed, and the
    observation is the pixel-wise max of the last two raw grayscale frames (Atari sprites
    flicker between frames);
  * the max-pooled frame is resized to 84x84 with area interpolation and pushed onto a stack of
    the last 4 such frames, kept as uint8 (the policy folds the /255 into its first layer);
  * rewards are the raw game score, never clipped; losing a life does not end the episode.

At reset, 1..noop_max raw no-op frames are emulated (the caller chooses the count, so that it is
seeded by the trainer, not by the environment), then FIRE is pressed for one agent step in games
whose minimal action set has FIRE. This matches gymnasium's ``AtariPreprocessing`` (on which the
tests check it frame for frame) plus the FireReset of OpenAI baselines.

Every emulated frame is counted, no-ops and FIRE included: ``episode_frames`` is exact.
"""

from __future__ import annotations

from dataclasses import dataclass

import ale_py
import cv2
import gymnasium as gym
import numpy as np

gym.register_envs(ale_py)

NOOP = ale_py.Action.NOOP
FIRE = ale_py.Action.FIRE


def noop_counts(rng: np.random.Generator, count: int, noop_max: int) -> np.ndarray:
    """`count` no-op counts for episode starts, each uniform in 1..noop_max (0 if noop_max is 0):
    the one no-op draw of every episode the project plays."""
    if noop_max <= 0:
        return np.zeros(count, dtype=np.int64)
    return rng.integers(1, noop_max + 1, size=count)


@dataclass(frozen=True)
class Preprocessing:
    """The preprocessing parameters (conf/env/atari.yaml holds the values and their
    sources)."""

    frame_skip: int = 4
    noop_max: int = 30
    screen_size: int = 84
    frame_stack: int = 4
    fire_reset: bool = True
    max_episode_frames: int = 108_000
    repeat_action_probability: float = 0.0


class AtariEnv:
    """One ALE emulator with the preprocessing above.

    ``reset`` and ``step`` return the frame stack as a (frame_stack, 84, 84) uint8 array that is
    this object's own buffer: it changes on the next step, so copy it to keep it.
    """

    def __init__(self, ale_id: str, prep: Preprocessing, seed: int = 0) -> None:
        self.prep = prep
        self._gym_env = gym.make(
            ale_id,
            frameskip=1,
            repeat_action_probability=prep.repeat_action_probability,
            full_action_space=False,
            obs_type="grayscale",
            # ALE has a frame cap of its own (108,000 in v5): make it ours, so that it never
            # ends an episode that our cap would not
            max_num_frames_per_episode=prep.max_episode_frames,
        )
        atari = self._gym_env.unwrapped
        assert isinstance(atari, ale_py.env.AtariEnv), "gym.make of an ALE id builds ale_py's env"
        atari.reset(seed=seed)  # seeds ALE's own generator and loads the ROM, once
        self.ale: ale_py.ALEInterface = atari.ale
        self.action_set: tuple[ale_py.Action, ...] = tuple(atari._action_set)
        self.action_meanings: list[str] = atari.get_action_meanings()
        self.n_actions = len(self.action_set)
        self._fire_index = self.action_set.index(FIRE) if FIRE in self.action_set else None

        height, width = self.ale.getScreenDims()
        # _raw[0] holds the last frame of a repeat, _raw[1] the one before it.
        self._raw = np.zeros((2, height, width), dtype=np.uint8)
        self._pooled = np.zeros((height, width), dtype=np.uint8)
        size = prep.screen_size
        self._stack = np.zeros((prep.frame_stack, size, size), dtype=np.uint8)

        self.episode_frames = 0  # every emulated frame of this episode
        self.episode_steps = 0  # agent steps chosen by the caller (FIRE at reset excluded)
        self.episode_return = 0.0  # raw, unclipped score of this episode
        self.terminated = False  # the game is over
        self.truncated = False  # max_episode_frames reached

    # -- the two calls a rollout makes --------------------------------------------------------

    def reset(self, noops: int) -> np.ndarray:
        """Start an episode with `noops` raw no-op frames (then FIRE where the game has it)."""
        if not 0 <= noops <= max(self.prep.noop_max, 0):
            raise ValueError(f"noops={noops} outside 0..{self.prep.noop_max}")
        ale = self.ale
        ale.reset_game()
        self.episode_frames = 0
        self.episode_steps = 0
        self.episode_return = 0.0
        self.terminated = self.truncated = False
        for _ in range(noops):
            ale.act(NOOP)
            self.episode_frames += 1
            if ale.game_over(with_truncation=False):  # as gymnasium does; not within 30 frames
                ale.reset_game()
        ale.getScreenGrayscale(self._raw[0])
        self._raw[1].fill(0)
        self._push_observation()
        self._stack[:-1] = self._stack[-1]  # the first observation fills the whole stack
        if self.prep.fire_reset and self._fire_index is not None:
            self._repeat(self.action_set[self._fire_index])
        return self._stack

    def step(self, action: int) -> tuple[np.ndarray, float, bool]:
        """Repeat minimal-set action `action`; return (frame stack, summed reward, episode over)."""
        reward = self._repeat(self.action_set[action])
        self.episode_steps += 1
        return self._stack, reward, self.terminated or self.truncated

    # -- internals ----------------------------------------------------------------------------

    def _repeat(self, ale_action: ale_py.Action) -> float:
        ale, skip = self.ale, self.prep.frame_skip
        reward = 0.0
        for t in range(skip):
            reward += ale.act(ale_action)
            self.episode_frames += 1
            # the game's own end only: ALE's game_over() is also true at its frame cap, which
            # would mark an episode stopped by the cap as terminated
            if ale.game_over(with_truncation=False):
                self.terminated = True
                break
            if self.episode_frames >= self.prep.max_episode_frames:
                self.truncated = True  # the cap is exact: it can end a repeat early
                break
            if t == skip - 2:
                ale.getScreenGrayscale(self._raw[1])
            elif t == skip - 1:
                ale.getScreenGrayscale(self._raw[0])
        self.episode_return += reward
        self._stack[:-1] = self._stack[1:]
        self._push_observation()
        return reward

    def _push_observation(self) -> None:
        raw = self._raw[0]
        if self.prep.frame_skip > 1:
            raw = np.maximum(self._raw[0], self._raw[1], out=self._pooled)
        size = self.prep.screen_size
        cv2.resize(raw, (size, size), dst=self._stack[-1], interpolation=cv2.INTER_AREA)

    def close(self) -> None:
        self._gym_env.close()
