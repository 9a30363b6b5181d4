"""How far a run (or an evaluation, or a sweep) has got, and when it will be done.

A run's budget is met at `budget.frames` training frames or, when `budget.generations` is set,
at that many generations, or, when `budget.target_return` is set, after the first generation
whose noise-free evaluation (`eval_return_mean`) reaches it, whichever comes first
(`Budget.met`). The share done is the larger of the two shares, and the time left is
extrapolated from what was measured: the training frames per second of the run so far for a
frame budget, its seconds per generation for a generation budget (a generation's frames vary
with the episode cap, its time less so).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from es_atari.core.config import Config


@dataclass(frozen=True)
class Budget:
    frames: int
    generations: int | None = None
    target_return: float | None = None

    @classmethod
    def of(cls, config: Config) -> Budget:
        budget = config.budget
        return cls(int(budget.frames), budget.generations, budget.target_return)

    def met(self, generations_done: int, frames: int, eval_return: float | None = None) -> bool:
        """Whether a run that has done this much, its last generation's evaluation scoring
        `eval_return`, has nothing left to do (a larger budget extends a finished run from its
        last checkpoint)."""
        reached = (
            self.target_return is not None
            and eval_return is not None
            and eval_return >= self.target_return
        )
        return (
            reached
            or frames >= self.frames
            or (self.generations is not None and generations_done >= self.generations)
        )


@dataclass(frozen=True)
class Remaining:
    fraction: float  # of the budget done, 0..1
    seconds: float | None  # left at the measured rate; None before anything was measured
    unit: str  # what binds: "frames" or "generations"
    done: float
    total: float


def remaining(generations_done: int, frames: int, wall_s: float, budget: Budget) -> Remaining:
    """The budget's binding share done and the seconds left at this run's measured rate."""
    by_frames = frames / budget.frames if budget.frames > 0 else 1.0
    by_gens = generations_done / budget.generations if budget.generations else -1.0
    if by_gens >= by_frames:
        unit, done, total, fraction = "generations", generations_done, budget.generations, by_gens
    else:
        unit, done, total, fraction = "frames", frames, budget.frames, by_frames
    fraction = min(max(fraction, 0.0), 1.0)
    seconds = None
    if wall_s > 0 and done > 0:
        seconds = max(float(total or 0) - done, 0.0) * (wall_s / done)
    return Remaining(fraction, seconds, unit, float(done), float(total or 0))


def duration(seconds: float | None) -> str:
    """`1h05m`, `4m10s`, `35s`; `?` when unknown."""
    if seconds is None or not math.isfinite(seconds):
        return "?"
    s = round(seconds)
    if s >= 3600:
        return f"{s // 3600}h{s % 3600 // 60:02d}m"
    if s >= 60:
        return f"{s // 60}m{s % 60:02d}s"
    return f"{s}s"


def count(value: float, unit: str) -> str:
    """100M frames, 1.2B frames, 3 generations."""
    if unit == "generations":
        return f"{int(value):,} generations"
    for size, suffix in ((1e9, "B"), (1e6, "M"), (1e3, "k")):
        if value >= size:
            return f"{value / size:.3g}{suffix} frames"
    return f"{int(value)} frames"


def budget_line(generations_done: int, frames: int, wall_s: float, budget: Budget) -> str:
    """`12.5% of 100M frames, ETA 1h32m` for the per-generation log line."""
    left = remaining(generations_done, frames, wall_s, budget)
    of = count(left.total, left.unit)
    return f"{100 * left.fraction:.1f}% of {of}, ETA {duration(left.seconds)}"


def evaluation_line(done: int, total: int, frames: int, wall_s: float, unit: str = "frames") -> str:
    """`eval 4/10 episodes (40%), 12,345 frames in 6s, ETA 9s` for the evaluation (`unit`:
    MuJoCo counts timesteps)."""
    eta = (total - done) * wall_s / done if done else None
    return (
        f"eval {done}/{total} episodes ({100 * done / total:.0f}%), {frames:,} {unit} in "
        f"{duration(wall_s)}, ETA {duration(eta)}"
    )
