"""The simulator's steps per second for `make bench-mujoco` (es_atari/bench_mujoco.py): the same
episodes stepped by `mj_step` alone, by gymnasium's `env.step` and by es_atari's `MujocoEnv.step`
(`simulator_rates`), on random actions or on a training run's kind of episodes
(`PolicyEpisodes`), in 1 process or several at once (`measure_simulator`).
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from es_atari.core import runlog
from es_atari.mujoco.tasks import task

if TYPE_CHECKING:
    from es_atari.blocks.obstat import ObNorm


@dataclass(frozen=True)
class SimulatorRates:
    """Steps/s of one process on the same episodes three ways (``simulator_rates``)."""

    mj_step: float  # data.ctrl[:] = a; mujoco.mj_step(model, data, nstep=frame_skip)
    gymnasium_step: float  # gymnasium's env.step (unwrapped: no TimeLimit or checker)
    env_step: float  # es_atari's MujocoEnv.step (the fast path where the task has one)
    steps: int  # steps timed, each way
    episodes: int
    # the same, per second of this process's CPU time (what other processes take is not in it)
    mj_step_per_cpu_s: float = 0.0
    gymnasium_step_per_cpu_s: float = 0.0
    env_step_per_cpu_s: float = 0.0


@dataclass(frozen=True)
class PolicyEpisodes:
    """Episodes like a training run's (`policy_episodes`): a theta perturbed by
    sigma * N(0, I) with the observation statistics it goes with, and the run's action noise;
    the theta is the run's initial one (policy.init(seed), the initial statistics: its first
    generation) unless ``theta`` and ``norm`` are given (a trained theta: `trained`)."""

    hidden: tuple[int, ...]
    ac_bins: str
    sigma: float
    ac_noise_std: float
    seed: int
    theta: np.ndarray | None = None
    norm: ObNorm | None = None

    def trained(self, run_dir: Path) -> PolicyEpisodes:
        """The same episodes about a finished run's theta_final.npy and obstat_final.json."""
        from es_atari.mujoco.files import read_final_norm

        theta = np.load(run_dir / runlog.FINAL_THETA_FILE)
        return replace(self, theta=theta, norm=read_final_norm(run_dir))


def policy_episodes(task_name: str, budget: str | None = None) -> PolicyEpisodes:
    """`PolicyEpisodes` of the training `measure_training` runs for this task and budget."""
    from es_atari.core.config import compose

    cfg = compose(
        [
            "env=mujoco",
            "policy=mlp",
            "es=mujoco",
            f"budget={budget or TRAINING_BUDGET.get(task_name, 'table1')}",
            f"game={task_name}",
            "seed=0",
        ]
    )
    return PolicyEpisodes(
        hidden=tuple(cfg.policy.hidden),
        ac_bins=cfg.policy.ac_bins or task(task_name).ac_bins,
        sigma=float(cfg.es.sigma),
        ac_noise_std=float(cfg.policy.ac_noise_std),
        seed=int(cfg.seed),
    )


def simulator_rates(
    name: str, seconds: float = 2.0, seed: int = 0, policy: PolicyEpisodes | None = None
) -> SimulatorRates:
    """For about ``seconds`` of the gymnasium loop, episodes each played three ways from the same
    reset (gymnasium's, seeded) with the same actions: gymnasium's ``env.step``, then
    ``mj_step`` alone at the task's frame skip (no Python env: the floor of any implementation),
    then ``MujocoEnv.step``. The three simulate the same states (``mj_step`` is all that moves
    MuJoCo's state in any of them), so they differ only in what each does besides. Only the
    steps are timed, per episode; resets are not.

    The actions: uniform random ones from ``default_rng(seed)`` (gymnasium's env decides where
    an episode ends: the task terminates, or the step cap), or with ``policy`` those of a
    training run's first generation (`PolicyEpisodes`), recorded by playing each episode once
    with ``MujocoEnv`` before the timed passes. Which states are simulated matters: on Humanoid
    a fresh linear policy's episodes cost more per ``mj_step`` than random actions' do."""
    import gymnasium as gym
    import mujoco
    from gymnasium.envs.mujoco.mujoco_env import MujocoEnv as GymMujocoEnv

    from es_atari.blocks.mlp import MLP
    from es_atari.blocks.obstat import ObStat
    from es_atari.mujoco.env import MujocoEnv

    clock = time.perf_counter
    env_id = task(name).env_id
    ref = gym.make(env_id, disable_env_checker=True)
    cap = ref.spec.max_episode_steps if ref.spec is not None else 1000
    assert cap is not None, f"{env_id} has a step cap"  # every task's is 1000
    ref = ref.unwrapped
    floor = gym.make(env_id, disable_env_checker=True).unwrapped
    assert isinstance(floor, GymMujocoEnv) and isinstance(ref.action_space, gym.spaces.Box)
    model, data, frame_skip = floor.model, floor.data, int(floor.frame_skip)
    ours = MujocoEnv(env_id)
    rng = np.random.default_rng(seed)
    low, high = ref.action_space.low.astype(np.float64), ref.action_space.high.astype(np.float64)
    if policy is not None:
        mlp = MLP.for_env(ours.ob_dim, ours.ac_low, ours.ac_high, policy.ac_bins, policy.hidden)
        theta0 = mlp.init(policy.seed) if policy.theta is None else policy.theta
        norm = ObStat.initial(ours.ob_dim).normalization() if policy.norm is None else policy.norm
    busy = {"mj_step": 0.0, "gymnasium_step": 0.0, "env_step": 0.0}
    cpu = dict.fromkeys(busy, 0.0)
    cpu_clock = time.thread_time
    steps = episodes = 0
    start = clock()
    while clock() - start < seconds or episodes == 0:
        env_seed = int(rng.integers(2**31))
        if policy is None:
            drawn = list(rng.uniform(low, high, (cap, low.size)))  # drawn before the clock
        else:  # a training episode's actions, recorded untimed
            eps = rng.standard_normal(theta0.size)
            theta = (theta0 + policy.sigma * eps).astype(np.float32)
            act = mlp.forward(mlp.unflatten(theta), norm)
            ob = ours.reset(env_seed)
            drawn, done = [], False
            while not done:
                a = act.float64(ob)
                if policy.ac_noise_std > 0:
                    a += policy.ac_noise_std * rng.standard_normal(a.shape)
                drawn.append(a)
                ob, _, done = ours.step(a)
        ref.reset(seed=env_seed)
        n = 0
        t0, c0 = clock(), cpu_clock()
        for a in drawn:
            n += 1
            if ref.step(a)[2]:
                break
        busy["gymnasium_step"] += clock() - t0
        cpu["gymnasium_step"] += cpu_clock() - c0
        actions = drawn[:n]
        floor.reset(seed=env_seed)
        ctrl = data.ctrl
        t0, c0 = clock(), cpu_clock()
        for a in actions:
            ctrl[:] = a
            mujoco.mj_step(model, data, nstep=frame_skip)
        busy["mj_step"] += clock() - t0
        cpu["mj_step"] += cpu_clock() - c0
        ours.reset(env_seed)
        t0, c0 = clock(), cpu_clock()
        for a in actions:
            ours.step(a)
        busy["env_step"] += clock() - t0
        cpu["env_step"] += cpu_clock() - c0
        steps += len(actions)
        episodes += 1
    for e in (ref, floor, ours):
        e.close()
    return SimulatorRates(
        mj_step=steps / busy["mj_step"],
        gymnasium_step=steps / busy["gymnasium_step"],
        env_step=steps / busy["env_step"],
        steps=steps,
        episodes=episodes,
        mj_step_per_cpu_s=steps / cpu["mj_step"],
        gymnasium_step_per_cpu_s=steps / cpu["gymnasium_step"],
        env_step_per_cpu_s=steps / cpu["env_step"],
    )


class SimulatorWorker:
    """A backend worker that times `simulator_rates` for a (task, seconds, seed, policy) task."""

    def run(self, job: tuple[str, float, int, PolicyEpisodes | None]) -> dict[str, float]:
        return asdict(simulator_rates(*job))

    def close(self) -> None:
        pass


SIMULATOR_WAYS = ("mj_step", "gymnasium_step", "env_step")


def measure_simulator(
    task: str, processes: int, seconds: float, policy: PolicyEpisodes | None = None
) -> dict[str, Any]:
    """`simulator_rates` in 1 process, then in `processes` processes at once (the pool
    backend's workers, as training's), their steps/s summed."""
    from es_atari.core.backends import make_backend

    one = asdict(simulator_rates(task, seconds, 0, policy))
    backend = make_backend("pool", SimulatorWorker, processes)
    try:
        each = backend.map([(task, seconds, seed, policy) for seed in range(processes)])
    finally:
        backend.close()
    summed: dict[str, Any] = {way: float(sum(r[way] for r in each)) for way in SIMULATOR_WAYS}
    summed["steps"] = int(sum(r["steps"] for r in each))
    summed["episodes"] = int(sum(r["episodes"] for r in each))
    for way in SIMULATOR_WAYS:  # all the processes' steps over all their CPU seconds
        cpu_s = sum(r["steps"] / r[f"{way}_per_cpu_s"] for r in each)
        summed[f"{way}_per_cpu_s"] = summed["steps"] / cpu_s
    return {"processes": processes, "one_process": one, "all_processes": summed}


def measure_simulators(
    task: str, processes: int, seconds: float, policy: PolicyEpisodes
) -> dict[str, Any]:
    """`measure_simulator` on a training run's kind of episodes, and on random actions'."""
    return {
        "policy_actions": measure_simulator(task, processes, seconds, policy),
        "random_actions": measure_simulator(task, processes, seconds, None),
    }


# The budget a task's training is measured at: Humanoid's walking budget (a linear policy, 460
# episodes a generation, every rollout's observations recorded), else Table 1's.
TRAINING_BUDGET = {"Humanoid": "humanoid_walk"}
