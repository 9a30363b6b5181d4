"""The MuJoCo tasks: the six of the paper's Table 1 and the Humanoid of its Figure 1.

Paper §4.1 (arXiv:1703.03864) compares ES to TRPO on HalfCheetah, Hopper, InvertedDoublePendulum,
InvertedPendulum, Swimmer and Walker2d, and shows 3D Humanoid walking (gym ``-v1`` on MuJoCo 1.31
in 2017); here they are gymnasium's ``-v5`` versions (docs/mujoco.md lists what differs and why it
matters for scores). Actions are binned (``uniform:10``) for Hopper and Swimmer and continuous
elsewhere, the only per-task switch the paper makes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ControlTask:
    """One MuJoCo task: the paper's name, the gymnasium id, the action mode, and the sizes its
    network is built from, so that the driver sizes theta without making a simulator
    (gymnasium's -v5 observation and action spaces, checked by tests/test_mujoco.py)."""

    name: str
    env_id: str
    ac_bins: str  # the reference's policy arg: "continuous:" or "uniform:10"
    ob_dim: int
    ac_dim: int
    ac_bound: float  # every actuator's ctrlrange is [-bound, bound] (float32 in the model)
    max_episode_steps: int = 1000  # the -v5 ids' TimeLimit (gym -v1's too)

    @property
    def ac_low(self) -> np.ndarray:
        return np.full(self.ac_dim, -self.ac_bound, dtype=np.float32).astype(np.float64)

    @property
    def ac_high(self) -> np.ndarray:
        return np.full(self.ac_dim, self.ac_bound, dtype=np.float32).astype(np.float64)

    @property
    def slug(self) -> str:  # its run directories' name
        return self.name


# Paper §4.1: actions discretised into 10 bins per component for Hopper and Swimmer only.
TASKS: dict[str, ControlTask] = {
    t.name: t
    for t in (
        ControlTask("HalfCheetah", "HalfCheetah-v5", "continuous:", 17, 6, 1.0),
        ControlTask("Hopper", "Hopper-v5", "uniform:10", 11, 3, 1.0),
        ControlTask("Humanoid", "Humanoid-v5", "continuous:", 348, 17, 0.4),
        ControlTask(
            "InvertedDoublePendulum", "InvertedDoublePendulum-v5", "continuous:", 9, 1, 1.0
        ),
        ControlTask("InvertedPendulum", "InvertedPendulum-v5", "continuous:", 4, 1, 3.0),
        ControlTask("Swimmer", "Swimmer-v5", "uniform:10", 8, 2, 1.0),
        ControlTask("Walker2d", "Walker2d-v5", "continuous:", 17, 6, 1.0),
    )
}


def task(name: str) -> ControlTask:
    """A task by paper name ("Hopper") or gymnasium id ("Hopper-v5"), case-insensitive."""
    key = name.lower().removesuffix("-v5")
    for t in TASKS.values():
        if key == t.name.lower():
            return t
    raise KeyError(f"unknown MuJoCo task {name!r}; known: {', '.join(TASKS)}")
