"""The six MuJoCo tasks of the paper's Table 1, a thin env wrapper and the episode runner.

Paper §4.1 (arXiv:1703.03864) compares ES to TRPO on HalfCheetah, Hopper, InvertedDoublePendulum,
InvertedPendulum, Swimmer and Walker2d (gym ``-v1`` on MuJoCo 1.31 in 2017); here they are
gymnasium's ``-v5`` versions (docs/mujoco.md lists what differs and why it matters for scores).
Actions are binned (``uniform:10``) for Hopper and Swimmer and continuous elsewhere, the only
per-task switch the paper makes.

The rollout follows the reference code, openai/evolution-strategies-starter
(``es_distributed/policies.py``, ``Policy.rollout``; ``es_distributed/es.py``,
``rollout_and_update_ob_stat``):

* an episode lasts until the env terminates or the step cap (the env's own limit, 1000 steps for
  all six tasks; ``episode_cutoff_mode: env_default`` in ``configurations/humanoid.json``);
* the policy's action gets ``N(0, action_noise**2)`` noise per component on training rollouts
  (``ac_noise_std`` 0.01); evaluation rollouts pass ``action_noise=0``;
* with probability ``record_prob`` (``calc_obstat_prob`` 0.01), decided once per episode before
  it starts, the raw observations the policy was fed (the reset one and every later one except
  the final, post-termination observation) are returned as an exact ``ObStat`` increment;
* the return is the undiscounted sum of rewards; steps count every ``env.step`` call exactly.

Independent of the Atari code: it needs numpy, gymnasium[mujoco] and the two sibling modules
``es_atari.mujoco.policy`` and ``es_atari.mujoco.obstat`` only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from es_atari.mujoco.obstat import ObNorm, ObStat
from es_atari.mujoco.policy import MLP

if TYPE_CHECKING:
    from numpy.random import Generator


@dataclass(frozen=True)
class Task:
    """One Table 1 task: the paper's name, the gymnasium id and the action mode."""

    name: str
    env_id: str
    ac_bins: str  # the reference's policy arg: "continuous:" or "uniform:10"


# Paper §4.1: actions discretised into 10 bins per component for Hopper and Swimmer only.
TASKS: dict[str, Task] = {
    t.name: t
    for t in (
        Task("HalfCheetah", "HalfCheetah-v5", "continuous:"),
        Task("Hopper", "Hopper-v5", "uniform:10"),
        Task("Humanoid", "Humanoid-v5", "continuous:"),
        Task("InvertedDoublePendulum", "InvertedDoublePendulum-v5", "continuous:"),
        Task("InvertedPendulum", "InvertedPendulum-v5", "continuous:"),
        Task("Swimmer", "Swimmer-v5", "uniform:10"),
        Task("Walker2d", "Walker2d-v5", "continuous:"),
    )
}


def task(name: str) -> Task:
    """A task by paper name ("Hopper") or gymnasium id ("Hopper-v5"), case-insensitive."""
    key = name.lower().removesuffix("-v5")
    for t in TASKS.values():
        if key == t.name.lower():
            return t
    raise KeyError(f"unknown MuJoCo task {name!r}; known: {', '.join(TASKS)}")


class MujocoEnv:
    """A gymnasium MuJoCo env reduced to ``reset(seed)`` / ``step(action)``.

    ``step`` returns ``(obs, reward, done)`` with ``done`` true when the env terminates or the
    step cap is reached. The cap is the wrapper's own (gymnasium's ``TimeLimit``, the env checker
    and order enforcement are bypassed: ``gym.make(...).unwrapped``), so ``steps`` (this
    episode) and ``total_steps`` (the env's lifetime) count ``step`` calls exactly. Observations
    are float64 as MuJoCo gives them; actions go to MuJoCo as given (the reference clips
    nothing: MuJoCo itself clamps controls to ``ctrlrange`` where the model says
    ``ctrllimited``, which every v5 model of these tasks does), unless ``clip_actions``.
    """

    def __init__(
        self,
        env_id: str,
        *,
        max_episode_steps: int | None = None,
        clip_actions: bool = False,
        **make_kwargs: Any,
    ) -> None:
        import gymnasium as gym  # deferred: importing this module must not need MuJoCo

        wrapped = gym.make(env_id, disable_env_checker=True, **make_kwargs)
        spec_cap = wrapped.spec.max_episode_steps if wrapped.spec is not None else None
        self.env_id = env_id
        self._env = wrapped.unwrapped
        cap = max_episode_steps if max_episode_steps is not None else spec_cap
        if cap is None or cap < 1:
            raise ValueError(f"{env_id}: no episode step cap (give max_episode_steps)")
        self.max_episode_steps = int(cap)
        self.clip_actions = clip_actions
        space = self._env.action_space
        self.ac_low = np.asarray(space.low, dtype=np.float64)
        self.ac_high = np.asarray(space.high, dtype=np.float64)
        self.ob_dim = int(np.prod(self._env.observation_space.shape))
        self.ac_dim = int(self.ac_low.size)
        self.steps = 0
        self.total_steps = 0
        self.terminated = False
        self.truncated = False
        self._open = False

    def reset(self, seed: int) -> np.ndarray:
        """Start an episode; ``seed`` fixes the env's initial-state noise."""
        obs, _ = self._env.reset(seed=int(seed))
        self.steps = 0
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
        obs, reward, terminated, truncated, _ = self._env.step(a)
        self.steps += 1
        self.total_steps += 1
        self.terminated = bool(terminated)
        self.truncated = bool(truncated) or (
            not self.terminated and self.steps >= self.max_episode_steps
        )
        done = self.terminated or self.truncated
        if done:
            self._open = False
        return np.asarray(obs, dtype=np.float64), float(reward), done

    def close(self) -> None:
        self._env.close()

    def __enter__(self) -> MujocoEnv:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def make_env(name: str, **kwargs: Any) -> MujocoEnv:
    """The wrapper for a Table 1 task by paper name or gymnasium id."""
    return MujocoEnv(task(name).env_id, **kwargs)


def make_policy(env: MujocoEnv, name: str | None = None, hidden: tuple[int, ...] = (64, 64)) -> MLP:
    """The paper's MLP for ``env`` with the task's action mode (by ``name`` or ``env.env_id``)."""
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
) -> EpisodeResult:
    """Run one episode of ``policy`` at ``theta`` with observations normalised by ``obstat``.

    Draws from ``rng`` in this order: the recording decision (``rng.random() < record_prob``,
    drawn only when ``record_prob > 0``, as the reference), the env seed (``rng.integers(2**31)``,
    unless ``seed`` is given), then ``ac_dim`` standard normals per step when
    ``action_noise > 0``. So a (theta, norm, rng state) triple gives one episode, bit for bit.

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
        a = act(ob).astype(np.float64)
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


# --- throughput measurement (docs/mujoco.md, "Steps per second") -------------------------------


@dataclass(frozen=True)
class StepRate:
    """Steps per second of one task in one process (docs/mujoco.md, "Steps per second")."""

    task: str
    bare: float  # gym.make(env_id).step with uniform random actions; resets not timed
    policy: float  # MLP forward + obs normalisation + noise + wrapper step; resets not timed
    rollout: float  # run_episode end to end: the policy column plus resets, as training runs
    rollout_cpu: float  # the same loop per second of this process's CPU time (load-independent)


def bare_step_rate(name: str, seconds: float = 2.0, seed: int = 0) -> float:
    """Steps/s of ``gym.make(env_id).step`` with uniform random actions from
    ``default_rng(seed)`` for about ``seconds`` (TimeLimit, order enforcing and the passive
    checker included, as any gymnasium user gets them); only the ``env.step`` calls are timed."""
    import time

    import gymnasium as gym

    clock = time.perf_counter
    rng = np.random.default_rng(seed)
    env = gym.make(task(name).env_id)
    low, high = env.action_space.low, env.action_space.high
    env.reset(seed=seed)
    n, busy, start = 0, 0.0, clock()
    while clock() - start < seconds:
        a = rng.uniform(low, high)
        t0 = clock()
        _, _, term, trunc, _ = env.step(a)
        busy += clock() - t0
        n += 1
        if term or trunc:
            env.reset(seed=int(rng.integers(2**31)))
    env.close()
    return n / busy


def measure_step_rate(name: str, seconds: float = 2.0, seed: int = 0) -> StepRate:
    """Time about ``seconds`` of each of the three loops of ``StepRate`` for one task.

    Bare: ``bare_step_rate``. Policy: the body of ``run_episode`` (``MLP.act`` on a
    fresh normc theta with ``ObStat.initial`` normalisation, N(0, 0.01**2) action noise,
    ``MujocoEnv.step``), again timing steps only. Rollout: whole ``run_episode`` calls, resets
    and episode set-up included; with the short episodes of an untrained policy this is lower
    than a trained policy's 1000-step episodes would give. ``rollout_cpu`` divides by the
    process's CPU time instead of wall time, which other processes on the machine affect less.
    """
    import time

    clock = time.perf_counter
    t = task(name)
    bare = bare_step_rate(name, seconds, seed)
    rng = np.random.default_rng(seed)

    with make_env(t.name) as menv:
        pol = make_policy(menv, t.name)
        theta = pol.init(seed)
        norm = ObStat.initial(menv.ob_dim).normalization()
        act = pol.forward(pol.unflatten(theta), norm)
        ob = menv.reset(seed)
        n, busy, start = 0, 0.0, clock()
        while clock() - start < seconds:
            t0 = clock()
            a = act(ob).astype(np.float64)
            a += 0.01 * rng.standard_normal(a.shape)
            ob, _, done = menv.step(a)
            busy += clock() - t0
            n += 1
            if done:
                ob = menv.reset(int(rng.integers(2**31)))
        with_policy = n / busy

        n, start, cpu0 = 0, clock(), time.process_time()
        while (elapsed := clock() - start) < seconds:
            n += run_episode(menv, pol, theta, norm, rng, 0.01).steps
        rollout = n / elapsed
        rollout_cpu = n / (time.process_time() - cpu0)
    return StepRate(t.name, bare, with_policy, rollout, rollout_cpu)


def main(argv: list[str] | None = None) -> None:
    """``python -m es_atari.mujoco.env [seconds]``: print steps/s of the six tasks, one process."""
    import os
    import sys

    args = sys.argv[1:] if argv is None else argv
    seconds = float(args[0]) if args else 2.0
    print(f"load average before: {os.getloadavg()}")
    print(f"{'steps/s':<24}{'bare env.step':>14}{'with MLP':>10}{'rollouts':>10}{'per CPU s':>11}")
    for name in TASKS:
        r = measure_step_rate(name, seconds)
        print(
            f"{r.task:<24}{r.bare:>14,.0f}{r.policy:>10,.0f}{r.rollout:>10,.0f}"
            f"{r.rollout_cpu:>11,.0f}"
        )
    print(f"load average after: {os.getloadavg()}")


if __name__ == "__main__":
    main()
