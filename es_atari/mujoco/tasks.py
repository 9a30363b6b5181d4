"""The MuJoCo tasks: the six of the paper's Table 1 and the Humanoid of its Figure 1.

Paper §4.1 (arXiv:1703.03864) compares ES to TRPO on HalfCheetah, Hopper, InvertedDoublePendulum,
InvertedPendulum, Swimmer and Walker2d, and shows 3D Humanoid walking (gym ``-v1`` on MuJoCo 1.31
in 2017); here they are gymnasium's ``-v5`` versions (docs/mujoco.md lists what differs and why it
matters for scores). Actions are binned (``uniform:10``) for Hopper and Swimmer and continuous
elsewhere, the only per-task switch the paper makes.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ControlTask:
    """One MuJoCo task: the paper's name, the gymnasium id and the action mode."""

    name: str
    env_id: str
    ac_bins: str  # the reference's policy arg: "continuous:" or "uniform:10"

    @property
    def slug(self) -> str:  # its run directories' name
        return self.name


# Paper §4.1: actions discretised into 10 bins per component for Hopper and Swimmer only.
TASKS: dict[str, ControlTask] = {
    t.name: t
    for t in (
        ControlTask("HalfCheetah", "HalfCheetah-v5", "continuous:"),
        ControlTask("Hopper", "Hopper-v5", "uniform:10"),
        ControlTask("Humanoid", "Humanoid-v5", "continuous:"),
        ControlTask("InvertedDoublePendulum", "InvertedDoublePendulum-v5", "continuous:"),
        ControlTask("InvertedPendulum", "InvertedPendulum-v5", "continuous:"),
        ControlTask("Swimmer", "Swimmer-v5", "uniform:10"),
        ControlTask("Walker2d", "Walker2d-v5", "continuous:"),
    )
}


def task(name: str) -> ControlTask:
    """A task by paper name ("Hopper") or gymnasium id ("Hopper-v5"), case-insensitive."""
    key = name.lower().removesuffix("-v5")
    for t in TASKS.values():
        if key == t.name.lower():
            return t
    raise KeyError(f"unknown MuJoCo task {name!r}; known: {', '.join(TASKS)}")
