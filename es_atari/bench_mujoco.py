"""`make bench-mujoco` / `python -m es_atari.bench_mujoco`: MuJoCo training's steps per second
beside the bare simulator's, measured in one run on this machine.

  simulator  the same episodes stepped three ways, in 1 process and in N processes at once,
            before and after the training (`simulator_rates`): MuJoCo's `mj_step` at the
            task's frame skip with no Python env (the floor), gymnasium's `env.step`, and
            es_atari's `MujocoEnv.step` (the fast path where there is one); on episodes like
            the training's first generation (`PolicyEpisodes`) and on random actions';
            `training_over_simulator` is training / `mj_step` on the former, at the same
            process count;
  bare      gymnasium's `env.step` with uniform random actions (`bare_step_rate`), in 1 process
            and in N processes at once, before and after the training, so that a machine
            whose speed drifts during the run shows it;
  training  ES at the task's budget (`TRAINING_BUDGET`: `humanoid_walk` for Humanoid, else
            `table1`) on the pool with N workers for a few generations, timesteps per second
            as progress.csv counts them (every rollout, evaluation rollouts included), over the
            generations after the first (the first includes starting the workers);
  ratio     training / bare at the same process count;
  side by side  N runs of 1 worker each at once (what `+launcher=parallel` does, and
            experiments/table1/run.sh), their steps/s summed, beside the one run of N workers.

A trained policy's longer episodes simulate at a different rate than these first generations'
(contacts change), so this is the start of a run, not its average: docs/mujoco.md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from es_atari.bench import add_run_arguments, worker_count
from es_atari.bench_machine import cpu_jiffies, cpu_model, cpu_shares, versions
from es_atari.bench_mujoco_summary import print_summary
from es_atari.bench_simulator import (
    SIMULATOR_WAYS,
    measure_simulators,
    policy_episodes,
)
from es_atari.bench_training import measure_side_by_side, measure_training
from es_atari.mujoco.tasks import TASKS, task

if TYPE_CHECKING:
    pass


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
    import gymnasium as gym

    clock = time.perf_counter
    rng = np.random.default_rng(seed)
    env = gym.make(task(name).env_id)
    assert isinstance(env.action_space, gym.spaces.Box)  # every task's actions are a box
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
    from es_atari.blocks.obstat import ObStat
    from es_atari.mujoco.env import run_episode, task_env, task_policy

    clock = time.perf_counter
    t = task(name)
    bare = bare_step_rate(name, seconds, seed)
    rng = np.random.default_rng(seed)

    with task_env(t.name) as menv:
        pol = task_policy(menv, t.name)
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


def print_rates(seconds: float) -> None:
    """Every task's `StepRate` in one process, as a table (docs/mujoco.md, "Steps per second")."""
    print(f"load average before: {os.getloadavg()}")
    print(f"{'steps/s':<24}{'bare env.step':>14}{'with MLP':>10}{'rollouts':>10}{'per CPU s':>11}")
    for name in TASKS:
        r = measure_step_rate(name, seconds)
        print(
            f"{r.task:<24}{r.bare:>14,.0f}{r.policy:>10,.0f}{r.rollout:>10,.0f}"
            f"{r.rollout_cpu:>11,.0f}"
        )
    print(f"load average after: {os.getloadavg()}")


class BareStepWorker:
    """A backend worker that times `bare_step_rate` for a (task, seconds, seed) task."""

    def run(self, job: tuple[str, float, int]) -> float:
        return bare_step_rate(*job)

    def close(self) -> None:
        pass


def _bare_many(task_name: str, processes: int, seconds: float) -> float:
    """Sum of `processes` simultaneous processes' bare steps/s (the pool backend's workers)."""
    from es_atari.core.backends import make_backend

    backend = make_backend("pool", BareStepWorker, processes)
    try:
        rates = backend.map([(task_name, seconds, seed) for seed in range(processes)])
    finally:
        backend.close()
    return float(sum(rates))


def measure_bare(task: str, processes: int, seconds: float) -> dict[str, float]:
    return {
        "steps_per_s_1": bare_step_rate(task, seconds, 0),
        f"steps_per_s_{processes}": _bare_many(task, processes, seconds),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--task", default="Hopper", help="one of es_atari/mujoco/tasks.py TASKS")
    parser.add_argument(
        "--rates",
        type=float,
        metavar="SECONDS",
        help="only print every task's steps/s in one process, SECONDS per loop (StepRate)",
    )
    add_run_arguments(parser)
    parser.add_argument("--bare-seconds", type=float, default=10.0)
    parser.add_argument(
        "--simulator-seconds",
        type=float,
        default=5.0,
        help="seconds of gymnasium's loop per simulator measurement (each also steps mj_step "
        "and MujocoEnv over the same episodes)",
    )
    parser.add_argument(
        "--budget", default=None, help="the training's budget (default: TRAINING_BUDGET, table1)"
    )
    parser.add_argument(
        "--one-worker",
        action="store_true",
        help="also train on a pool of 1 worker, beside mj_step in 1 process (the driver then "
        "has a core of its own)",
    )
    parser.add_argument("--out", default=None, help="JSON (default: runs/bench/mujoco-<task>.json)")
    parser.add_argument(
        "--side-by-side",
        action="store_true",
        help="also train --workers runs of 1 worker each at once (+launcher=parallel)",
    )
    args = parser.parse_args(argv)
    if args.rates is not None:
        print_rates(args.rates)
        return 0

    if args.task not in TASKS:
        print(f"error: --task {args.task!r} is invalid; valid: {', '.join(TASKS)}", file=sys.stderr)
        return 2
    workers = worker_count(args)
    if workers is None:
        return 2

    def say(msg: str) -> None:
        print(f"[bench-mujoco] {msg}", flush=True)

    load_before = os.getloadavg()
    jiffies = {"start": cpu_jiffies()}
    say(
        f"{args.task}: bare env.step, 1 and {workers} process(es), {args.bare_seconds:g} s each ..."
    )
    before = measure_bare(args.task, workers, args.bare_seconds)
    say(
        f"the same episodes by mj_step, gymnasium's step and MujocoEnv.step, 1 and {workers} "
        f"process(es), {args.simulator_seconds:g} s of gymnasium's each ..."
    )
    jiffies["simulator_before"] = cpu_jiffies()
    episodes = policy_episodes(args.task, args.budget)
    sim_before = measure_simulators(args.task, workers, args.simulator_seconds, episodes)
    say(f"training on the pool with {workers} worker(s), {args.generations} generations ...")
    jiffies["training"] = cpu_jiffies()
    with tempfile.TemporaryDirectory(prefix="es-bench-mujoco-") as tmp:
        run_root = Path(tmp)
        training = measure_training(args.task, workers, args.generations, run_root, args.budget)
        jiffies["training_end"] = cpu_jiffies()
        trained = episodes.trained(run_root / f"{args.task}-workers{workers}")
        one_worker = None
        if args.one_worker and workers > 1:
            say(f"training on the pool with 1 worker, {args.generations} generations ...")
            one_worker = measure_training(args.task, 1, args.generations, Path(tmp), args.budget)
        side = None
        if args.side_by_side:
            say(f"{workers} runs of 1 worker each at once, {args.generations} generations ...")
            side = measure_side_by_side(args.task, workers, args.generations, Path(tmp))
    say("the simulator again ...")
    jiffies["simulator_after"] = cpu_jiffies()
    sim_after = measure_simulators(args.task, workers, args.simulator_seconds, trained)
    jiffies["simulator_after_end"] = cpu_jiffies()
    say("bare env.step again ...")
    after = measure_bare(args.task, workers, args.bare_seconds)
    jiffies["end"] = cpu_jiffies()
    key = f"steps_per_s_{workers}"
    bare_n = (before[key] + after[key]) / 2

    def mean_rate(actions: str, processes: str, way: str) -> float:
        """A simulator rate, the mean of its measurements before and after the training."""
        return (sim_before[actions][processes][way] + sim_after[actions][processes][way]) / 2

    floor_n = {way: mean_rate("policy_actions", "all_processes", way) for way in SIMULATOR_WAYS}
    floor_cpu = {
        f"{way}_per_cpu_s": mean_rate("policy_actions", "all_processes", f"{way}_per_cpu_s")
        for way in SIMULATOR_WAYS
    }
    floor_random = {
        way: mean_rate("random_actions", "all_processes", way) for way in SIMULATOR_WAYS
    }
    shares = {}
    if jiffies["start"]:
        shares = {
            "simulator_before": cpu_shares(jiffies["simulator_before"], jiffies["training"]),
            "training": cpu_shares(jiffies["training"], jiffies["training_end"]),
            "simulator_after": cpu_shares(
                jiffies["simulator_after"], jiffies["simulator_after_end"]
            ),
            "whole_run": cpu_shares(jiffies["start"], jiffies["end"]),
        }
    result = {
        "task": args.task,
        "workers": workers,
        "cpu": platform.processor() or platform.machine(),
        "cpu_model": cpu_model(),
        "cores": os.cpu_count(),
        "versions": versions(),
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
        "cpu_share": shares,
        "bare_before": before,
        "bare_after": after,
        "simulator_episodes": {
            "policy_actions": (
                f"a training run's: theta + {episodes.sigma:g} * N(0, I), a new draw each "
                f"episode (policy.hidden={list(episodes.hidden)}, {episodes.ac_bins}, action "
                f"noise {episodes.ac_noise_std:g}), before the training about its initial "
                f"theta (policy.init({episodes.seed}), the initial observation statistics: its "
                "first generation), after it about the measured training's theta_final.npy "
                "and obstat_final.json (its last generation)"
            ),
            "random_actions": "uniform in the action space",
        },
        "simulator_before": sim_before,
        "simulator_after": sim_after,
        "training": training,
        "training_over_bare": training["steps_per_s"] / bare_n,
        # steps/s, all with `workers` processes at once; the simulator's on a first
        # generation's episodes, the mean of its measurements before and after the training
        "rates": {
            "mj_step": floor_n["mj_step"],
            "gymnasium_step": floor_n["gymnasium_step"],
            "env_step": floor_n["env_step"],
            "training": training["steps_per_s"],
        },
        "rates_random_actions": floor_random,
        # timesteps per CPU second: training's over the driver's and all its workers' CPU
        # time, the simulator's over its processes' (with `workers` processes at once)
        "rates_per_cpu_s": {
            "mj_step": floor_cpu["mj_step_per_cpu_s"],
            "gymnasium_step": floor_cpu["gymnasium_step_per_cpu_s"],
            "env_step": floor_cpu["env_step_per_cpu_s"],
            "training": training["steps_per_cpu_s"],
        },
        "training_over_simulator": (
            training["steps_per_cpu_s"] / floor_cpu["mj_step_per_cpu_s"]
            if training["steps_per_cpu_s"]
            else None
        ),
        "training_over_simulator_cores": (
            f"per core: timesteps per CPU second, training's (the pool of {workers} workers "
            f"and its driver, every process of the run) over mj_step's ({workers} processes "
            "at once, each stepping its own episodes); what other processes take of the "
            "machine (cpu_share) is in neither. training_over_simulator_wall: the same "
            "runs' timesteps per second of wall time"
        ),
        "training_over_simulator_wall": training["steps_per_s"] / floor_n["mj_step"],
        "training_over_simulator_random_actions": training["steps_per_s"] / floor_random["mj_step"],
        "training_over_gymnasium": training["steps_per_s"] / floor_n["gymnasium_step"],
        **({"side_by_side": side} if side else {}),
        **(
            {
                "training_one_worker": one_worker,
                "training_one_worker_over_simulator_one_process": one_worker["steps_per_s"]
                / mean_rate("policy_actions", "one_process", "mj_step"),
            }
            if one_worker
            else {}
        ),
        "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    out = Path(args.out or f"runs/bench/mujoco-{args.task}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")

    print_summary(result, out, os.getloadavg()[0])
    return 0


if __name__ == "__main__":
    sys.exit(main())
