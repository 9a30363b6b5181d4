"""How long TRPO's own 5M-timestep runs would take here: the cost of Table 1's optional TRPO column.

Issue-level question: can today's `-v5` TRPO levels be measured beside the paper's (Salimans et
al. 2017, §4.1 and Table 3 take them from TRPO at 5M timesteps on gym `-v1`)? This times
sb3-contrib's TRPO with the paper's policy (two hidden layers of 64 tanh units, §4.1) for a few
updates on one core and prints steps/s; 5e6 / steps/s is one task's run on one core.

sb3-contrib is not a dependency of es-atari; install it beside the project to run this:
    .venv/bin/pip install sb3-contrib==2.9.2
    .venv/bin/python -m experiments.table1.trpo_throughput Hopper Walker2d HalfCheetah
"""

import argparse
import json
import time

import gymnasium as gym
import torch

TRPO_TIMESTEPS = 5_000_000  # the paper's TRPO reference point (Table 1's caption)


def measure(task: str, timesteps: int) -> dict[str, float | str]:
    from sb3_contrib import TRPO  # optional: only this script needs it

    model = TRPO(
        "MlpPolicy",
        gym.make(f"{task}-v5"),
        seed=0,
        n_steps=1024,
        batch_size=128,
        policy_kwargs={"net_arch": [64, 64], "activation_fn": torch.nn.Tanh},
    )
    start = time.perf_counter()
    model.learn(timesteps)
    wall_s = time.perf_counter() - start
    steps_per_s = timesteps / wall_s
    return {
        "task": task,
        "timesteps": timesteps,
        "wall_s": round(wall_s, 1),
        "steps_per_s": round(steps_per_s),
        "minutes_for_5M_on_one_core": round(TRPO_TIMESTEPS / steps_per_s / 60, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("tasks", nargs="+", help="MuJoCo task names, e.g. Hopper")
    parser.add_argument("--timesteps", type=int, default=30 * 1024, help="timed per task")
    args = parser.parse_args()
    torch.set_num_threads(1)  # one run per core, as a sweep of them would run
    for task in args.tasks:
        print(json.dumps(measure(task, args.timesteps)), flush=True)


if __name__ == "__main__":
    main()
