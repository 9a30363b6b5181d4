"""A thin wrapper of a gymnasium MuJoCo env (es_atari/mujoco/tasks.py names the tasks), and the
episode runner.

The rollout follows the reference code, openai/evolution-strategies-starter
(``es_distributed/policies.py``, ``Policy.rollout``; ``es_distributed/es.py``,
``rollout_and_update_ob_stat``):

* an episode lasts until the env terminates or the step cap (the env's own limit, 1000 steps for
  every task here; ``episode_cutoff_mode: env_default`` in ``configurations/humanoid.json``);
* the policy's action gets ``N(0, action_noise**2)`` noise per component on training rollouts
  (``ac_noise_std`` 0.01); evaluation rollouts pass ``action_noise=0``;
* with probability ``record_prob`` (``calc_obstat_prob`` 0.01), decided once per episode before
  it starts, the raw observations the policy was fed (the reset one and every later one except
  the final, post-termination observation) are returned as an exact ``ObStat`` increment;
* the return is the undiscounted sum of rewards; steps count every ``env.step`` call exactly.

Humanoid-v5's step is computed from ``MjData`` (``HumanoidV5Step``, es_atari/mujoco/fast.py),
not by gymnasium's ``HumanoidEnv.step``: the same MuJoCo calls and the same arithmetic, without
its info dict and per-call overheads, so observations, rewards and terminations are gymnasium's
bit for bit (tests/test_mujoco_fast_env.py). Resets stay gymnasium's own.

It needs numpy, gymnasium[mujoco] and its siblings ``es_atari.mujoco.fast``,
``es_atari.blocks.mlp``, ``es_atari.blocks.obstat`` and ``es_atari.mujoco.tasks`` only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from es_atari.blocks.mlp import MLP
from es_atari.blocks.obstat import ObNorm, ObStat
from es_atari.mujoco.fast import fast_step_for
from es_atari.mujoco.tasks import task

if TYPE_CHECKING:
    from numpy.random import Generator


class MujocoEnv:
    """A gymnasium MuJoCo env reduced to ``reset(seed)`` / ``step(action)``.

    ``step`` returns ``(obs, reward, done)`` with ``done`` true when the env terminates or the
    step cap is reached. The cap is the wrapper's own (gymnasium's ``TimeLimit``, the env checker
    and order enforcement are bypassed: ``gym.make(...).unwrapped``), so ``steps`` (this
    episode) and ``total_steps`` (the env's lifetime) count ``step`` calls exactly. Observations
    are float64 as MuJoCo gives them; actions go to MuJoCo as given (the reference clips
    nothing: MuJoCo itself clamps controls to ``ctrlrange`` where the model says
    ``ctrllimited``, which every v5 model of these tasks does), unless ``clip_actions``. With
    ``fast`` (the default), the tasks ``fast_step_for`` knows step without gymnasium's
    ``step``, to the same observations, rewards and terminations.
    """

    def __init__(
        self,
        env_id: str,
        *,
        max_episode_steps: int | None = None,
        clip_actions: bool = False,
        fast: bool = True,
        **make_kwargs: Any,
    ) -> None:
        import gymnasium as gym  # deferred: importing this module must not need MuJoCo
        from gymnasium.envs.mujoco.mujoco_env import MujocoEnv as GymMujocoEnv

        wrapped = gym.make(env_id, disable_env_checker=True, **make_kwargs)
        spec_cap = wrapped.spec.max_episode_steps if wrapped.spec is not None else None
        self.env_id = env_id
        env = wrapped.unwrapped
        assert isinstance(env, GymMujocoEnv), f"{env_id} is not a gymnasium MuJoCo env"
        self._env = env
        cap = max_episode_steps if max_episode_steps is not None else spec_cap
        if cap is None or cap < 1:
            raise ValueError(f"{env_id}: no episode step cap (give max_episode_steps)")
        self.max_episode_steps = int(cap)
        self.clip_actions = clip_actions
        space, ob_space = self._env.action_space, self._env.observation_space
        assert isinstance(space, gym.spaces.Box) and isinstance(ob_space, gym.spaces.Box)
        self.ac_low = np.asarray(space.low, dtype=np.float64)
        self.ac_high = np.asarray(space.high, dtype=np.float64)
        self.ob_dim = int(np.prod(ob_space.shape))
        self.ac_dim = int(self.ac_low.size)
        self.steps = 0
        self.total_steps = 0
        self.episode_return = 0.0  # this episode's so far (a video's score strip reads it)
        self.terminated = False
        self.truncated = False
        self._open = False
        self._plain_scene = False
        # the fast step where there is one (``fast_step_for``), else gymnasium's own
        self._fast = fast_step_for(self._env) if fast else None

    def reset(self, seed: int) -> np.ndarray:
        """Start an episode; ``seed`` fixes the env's initial-state noise."""
        obs, _ = self._env.reset(seed=int(seed))
        if self._fast is not None:
            self._fast.sync()
        self.steps = 0
        self.episode_return = 0.0
        self.terminated = False
        self.truncated = False
        self._open = True
        return np.asarray(obs, dtype=np.float64)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool]:
        """One env step: ``(obs, reward, done)``; stepping a finished episode is an error."""
        if not self._open:
            raise RuntimeError("step() before reset() or after the episode ended")
        a = np.asarray(action, dtype=np.float64)
        if self.clip_actions:
            a = np.clip(a, self.ac_low, self.ac_high)
        if self._fast is not None:
            obs, reward, terminated = self._fast.step(a)
            truncated = False  # gymnasium's step never truncates: TimeLimit does, bypassed here
        else:
            # [arg-type]: gymnasium annotates a float32 action; MuJoCo's controls are float64
            # and the action goes to them as given
            obs, reward, terminated, truncated, _ = self._env.step(a)  # type: ignore[arg-type]
        self.steps += 1
        self.total_steps += 1
        self.episode_return += float(reward)
        self.terminated = bool(terminated)
        self.truncated = bool(truncated) or (
            not self.terminated and self.steps >= self.max_episode_steps
        )
        done = self.terminated or self.truncated
        if done:
            self._open = False
        return np.asarray(obs, dtype=np.float64), float(reward), done

    def render(self) -> np.ndarray:
        """The scene as RGB (an env made with ``render_mode="rgb_array"``); rendering reads the
        simulation's state and changes none of it, so an episode's return is the same. Without
        shadows and reflections: on a CPU's software OpenGL they cost about 3/4 of each frame."""
        if not self._plain_scene:
            import mujoco

            self._env.render()  # the first render makes the viewer and its scene
            viewer = self._env.mujoco_renderer.viewer
            assert viewer is not None, "the render above made it"
            flags = viewer.scn.flags
            flags[mujoco.mjtRndFlag.mjRND_SHADOW] = flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
            self._plain_scene = True
        return np.asarray(self._env.render())

    @property
    def steps_per_second(self) -> int:
        """Env steps in a second of simulated time: a video's frame rate."""
        return int(self._env.metadata.get("render_fps") or round(1 / self._env.dt))

    def close(self) -> None:
        self._env.close()

    def __enter__(self) -> MujocoEnv:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def task_env(name: str, **kwargs: Any) -> MujocoEnv:
    """The wrapper for a task by paper name or gymnasium id (a run's env, from its config, is
    es_atari/mujoco/replica.py `make_env`)."""
    return MujocoEnv(task(name).env_id, **kwargs)


def task_policy(env: MujocoEnv, name: str | None = None, hidden: tuple[int, ...] = (64, 64)) -> MLP:
    """The paper's MLP for ``env`` with the task's action mode (by ``name`` or ``env.env_id``);
    a run's, from its config, is es_atari/mujoco/replica.py `make_policy`."""
    t = task(name if name is not None else env.env_id)
    return MLP.for_env(env.ob_dim, env.ac_low, env.ac_high, t.ac_bins, hidden)


@dataclass(frozen=True)
class EpisodeResult:
    """One rollout: return, exact step count, how it ended, and the obstat increment if any."""

    ret: float
    steps: int
    terminated: bool
    truncated: bool
    obstat: ObStat | None  # None unless this episode was chosen for recording


def run_episode(
    env: MujocoEnv,
    policy: MLP,
    theta: np.ndarray,
    obstat: ObStat | ObNorm,
    rng: Generator,
    action_noise: float = 0.0,
    step_cap: int | None = None,
    *,
    record_prob: float = 0.0,
    seed: int | None = None,
    screens: list[np.ndarray] | None = None,
    max_screens: int = 0,
) -> EpisodeResult:
    """Run one episode of ``policy`` at ``theta`` with observations normalised by ``obstat``.

    Draws from ``rng`` in this order: the recording decision (``rng.random() < record_prob``,
    drawn only when ``record_prob > 0``, as the reference), the env seed (``rng.integers(2**31)``,
    unless ``seed`` is given), then ``ac_dim`` standard normals per step when
    ``action_noise > 0``. So a (theta, norm, rng state) triple gives one episode, bit for bit.

    ``screens`` (a list, for a video) gets the rendered scene before each of the first
    ``max_screens`` steps; the env must have been made to render.

    ``step_cap`` lowers the env's own limit (reference: ``min(timestep_limit, env limit)``).
    Pass an ``ObNorm`` (``ObStat.normalization()``, computed once per generation) to avoid
    recomputing mean and std per episode.
    """
    norm = obstat.normalization() if isinstance(obstat, ObStat) else obstat
    record = record_prob > 0 and bool(rng.random() < record_prob)
    env_seed = int(rng.integers(2**31)) if seed is None else int(seed)
    cap = env.max_episode_steps if step_cap is None else min(int(step_cap), env.max_episode_steps)
    if cap < 1:
        raise ValueError(f"step_cap must be >= 1, got {step_cap}")

    act = policy.forward(policy.unflatten(theta), norm)
    ob = env.reset(env_seed)
    seen: list[np.ndarray] = []
    ret = 0.0
    steps = 0
    done = False
    while not done:
        if record:
            seen.append(ob)
        if screens is not None and len(screens) < max_screens:
            screens.append(env.render())  # the scene the action is chosen in
        a = act.float64(ob)  # act(ob).astype(np.float64)
        if action_noise > 0:
            a += action_noise * rng.standard_normal(a.shape)
        ob, reward, done = env.step(a)
        ret += reward
        steps += 1
        if steps >= cap and not done:
            done = True
    inc = ObStat.from_observations(np.stack(seen)) if record else None
    return EpisodeResult(
        ret=ret,
        steps=steps,
        terminated=env.terminated,
        truncated=not env.terminated,
        obstat=inc,
    )
