"""`make bench-mujoco` / `python -m es_atari.bench_mujoco`: MuJoCo training's steps per second
beside the bare simulator's, measured in one run on this machine.

  bare      gymnasium's `env.step` with uniform random actions (`bare_step_rate`), in 1 process
            and in N processes at once, before and after the training, so that a machine
            whose speed drifts during the run shows it;
  training  ES at the `table1` budget's settings (conf/es/mujoco.yaml) on the pool with N
            workers for a few generations, timesteps per second as progress.csv counts them
            (every rollout, evaluation rollouts included), over the generations after the first
            (the first includes starting the workers);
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
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from es_atari.bench import add_run_arguments, worker_count
from es_atari.core import runlog
from es_atari.mujoco.tasks import TASKS, task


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
    from es_atari.mujoco.env import run_episode, task_env, task_policy
    from es_atari.mujoco.obstat import ObStat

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


def measure_training(task: str, workers: int, generations: int, run_root: Path) -> dict[str, Any]:
    from es_atari.core.config import compose
    from es_atari.core.loop import train

    cfg = compose(
        [
            "env=mujoco",
            "policy=mlp",
            "es=mujoco",
            "budget=table1",
            f"game={task}",
            "seed=0",
            "backend=pool",
            f"backend.workers={workers}",
            f"budget.generations={generations}",
            "evaluate.at_end=false",
        ]
    )
    run_dir = train(cfg, run_root / f"{task}-workers{workers}")
    df = pd.read_csv(run_dir / runlog.PROGRESS_FILE)
    steady = df.iloc[1:]  # generation 0 includes spawning the workers and opening the table
    steps = df["frames"].diff().iloc[steady.index]  # MuJoCo's frames are timesteps
    seconds = float(steady["generation_s"].sum())
    return {
        "steps_per_s": float(steps.sum() / seconds),
        "steps_per_s_by_generation": [float(x) for x in steady["frames_per_s"]],
        "generations_measured": len(steady),
        "steps_measured": int(steps.sum()),
        "seconds_measured": seconds,
        "episodes_measured": int(df["episodes"].diff().iloc[steady.index].sum()),
        "busy_frac": float(steady["busy_frac"].mean()),
        "eval_return_mean_last": float(df["eval_return_mean"].iloc[-1]),
    }


def measure_side_by_side(task: str, runs: int, generations: int, run_root: Path) -> dict[str, Any]:
    """`runs` trainings of 1 worker each at once, each in a process of its own."""
    code = (
        "import json, sys; from pathlib import Path; "
        "from es_atari.bench_mujoco import measure_training; "
        "print(json.dumps(measure_training(sys.argv[1], 1, int(sys.argv[2]), Path(sys.argv[3]))))"
    )
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", code, task, str(generations), str(run_root / f"run{i}")],
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        for i in range(runs)
    ]
    results = []
    for proc in procs:
        out, _ = proc.communicate()
        if proc.returncode != 0:
            raise RuntimeError(
                f"a side-by-side training run ended with exit status {proc.returncode}"
            )
        results.append(json.loads(out.strip().splitlines()[-1]))
    return {
        "runs": runs,
        "steps_per_s": float(sum(r["steps_per_s"] for r in results)),
        "steps_per_s_by_run": [r["steps_per_s"] for r in results],
        "busy_frac": float(sum(r["busy_frac"] for r in results) / runs),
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
    say(
        f"{args.task}: bare env.step, 1 and {workers} process(es), {args.bare_seconds:g} s each ..."
    )
    before = measure_bare(args.task, workers, args.bare_seconds)
    say(f"training on the pool with {workers} worker(s), {args.generations} generations ...")
    with tempfile.TemporaryDirectory(prefix="es-bench-mujoco-") as tmp:
        training = measure_training(args.task, workers, args.generations, Path(tmp))
        side = None
        if args.side_by_side:
            say(f"{workers} runs of 1 worker each at once, {args.generations} generations ...")
            side = measure_side_by_side(args.task, workers, args.generations, Path(tmp))
    say("bare env.step again ...")
    after = measure_bare(args.task, workers, args.bare_seconds)
    key = f"steps_per_s_{workers}"
    bare_n = (before[key] + after[key]) / 2
    result = {
        "task": args.task,
        "workers": workers,
        "cpu": platform.processor() or platform.machine(),
        "cores": os.cpu_count(),
        "load_average_before": load_before,
        "load_average_after": os.getloadavg(),
        "bare_before": before,
        "bare_after": after,
        "training": training,
        "training_over_bare": training["steps_per_s"] / bare_n,
        **({"side_by_side": side} if side else {}),
        "time": time.strftime("%Y-%m-%dT%H:%M:%S"),
    }
    out = Path(args.out or f"runs/bench/mujoco-{args.task}.json")
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(result, indent=2) + "\n")

    rows = [
        ("bare env.step, 1 process, before / after", "steps_per_s_1"),
        (f"bare env.step, {workers} processes at once, before / after", key),
    ]
    lines = [(label, f"{before[k]:,.0f} / {after[k]:,.0f}") for label, k in rows]
    per_gen = ", ".join(f"{x:,.0f}" for x in training["steps_per_s_by_generation"])
    lines += [
        (
            f"training, pool with {workers} workers, generations 1-{args.generations - 1}",
            f"{training['steps_per_s']:,.0f}",
        ),
        ("  per generation", per_gen),
        ("training / bare, same process count", f"{result['training_over_bare']:.3f}"),
        ("worker busy fraction", f"{training['busy_frac']:.3f}"),
    ]
    if side:
        runs = " + ".join(f"{x:,.0f}" for x in side["steps_per_s_by_run"])
        lines += [
            (f"{workers} runs of 1 worker side by side, summed", f"{side['steps_per_s']:,.0f}"),
            ("  per run", runs),
            (
                "side by side / one run of all workers",
                f"{side['steps_per_s'] / training['steps_per_s']:.3f}",
            ),
        ]
    lines += [
        ("load average before / after", f"{load_before[0]:.2f} / {os.getloadavg()[0]:.2f}"),
    ]
    width = max(len(label) for label, _ in lines)
    print(f"\n{args.task}, steps/s ({result['cpu']}, {result['cores']} cores)")
    for label, value in lines:
        print(f"  {label:<{width}}  {value}")
    print(f"\nwritten: {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
