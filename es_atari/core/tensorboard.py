"""Live curves in TensorBoard, optional and off by default: `+logging=tensorboard`.

    pip install -e ".[tb]"          # the `tensorboard` package (torch.utils.tensorboard needs it)
    python -m es_atari game=Pong +logging=tensorboard
    tensorboard --logdir runs/      # every run under runs/, each its own curve

With the switch on, every progress.csv row is also written, as it is written, to TensorBoard
event files in `<run dir>/tensorboard/`: each numeric column of the row (runlog.PROGRESS_COLUMNS;
all but theta_sha256) as a scalar with the row's training `frames` as its step, under the tags
of COLUMN_TAGS (returns/, episodes/, update/, throughput/, counters/). progress.csv stays the
source of truth; the event files are a view of it.

A resumed run redoes the generations after its checkpoint, so the rows logged after it (a run
killed mid-way) are written again. Its writer starts with `purge_step` = the checkpoint's frames
+ 1: TensorBoard then drops every earlier event at or above that step, so each generation is
shown once, with the values progress.csv keeps. Nothing already written is rewritten: each
writer appends its own new event file.

The switch is a Hydra callback (conf/logging/tensorboard.yaml): it turns the writer on
for the jobs of that command only, and is recorded in the run's .hydra/hydra.yaml and
overrides.yaml (so the command that continues a run keeps it). It changes no result.
"""

from __future__ import annotations

import atexit
import logging
import math
from pathlib import Path
from typing import Any

log = logging.getLogger("es_atari")

DIR = "tensorboard"

# progress.csv column -> TensorBoard tag. Every numeric column is here (a test checks).
COLUMN_TAGS: dict[str, str] = {
    "pop_return_mean": "returns/pop_return_mean",
    "pop_return_median": "returns/pop_return_median",
    "pop_return_max": "returns/pop_return_max",
    "pop_return_min": "returns/pop_return_min",
    "pop_return_std": "returns/pop_return_std",
    "eval_return_mean": "returns/eval_return_mean",
    "episode_cap": "episodes/episode_cap",
    "pop_length_mean": "episodes/pop_length_mean",
    "pop_truncated_frac": "episodes/pop_truncated_frac",
    "pop_length_min": "episodes/pop_length_min",
    "pop_length_p10": "episodes/pop_length_p10",
    "pop_length_median": "episodes/pop_length_median",
    "pop_length_p90": "episodes/pop_length_p90",
    "pop_length_max": "episodes/pop_length_max",
    "eval_episodes": "episodes/eval_episodes",
    "update_norm": "update/update_norm",
    "gradient_norm": "update/gradient_norm",
    "theta_norm": "update/theta_norm",
    "frames_per_s": "throughput/frames_per_s",
    "generation_s": "throughput/generation_s",
    "busy_frac": "throughput/busy_frac",
    "bytes_per_worker": "throughput/bytes_per_worker",
    "workers": "throughput/workers",
    "worker_failures": "throughput/worker_failures",
    "cpu_s": "throughput/cpu_s",
    "shared_fallbacks": "throughput/shared_fallbacks",
    "maps": "throughput/maps",
    "unused_episodes": "throughput/unused_episodes",
    "play_s": "throughput/play_s",
    "split_s": "throughput/split_s",
    "tell_s": "throughput/tell_s",
    "cut_episodes": "throughput/cut_episodes",
    "generation": "counters/generation",
    "steps": "counters/steps",
    "episodes": "counters/episodes",
    "wall_s": "counters/wall_s",
    "eval_frames": "counters/eval_frames",
}
NOT_SCALARS = ("frames", "theta_sha256")  # the step, and a digest

_enabled: dict[str, Any] = {}  # set by the callback for the job it runs in
_open: list[Any] = []


class Board:
    """What the training loop writes each progress row to; this one writes nothing."""

    def write(self, row: dict[str, Any]) -> None:
        pass

    def close(self) -> None:
        pass


class TensorBoardWriter(Board):
    def __init__(self, log_dir: Path, purge_step: int) -> None:
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError as e:
            raise ImportError(
                f"+logging=tensorboard needs the tensorboard package ({e}); install it with "
                'pip install -e ".[tb]"'
            ) from None
        self.log_dir = log_dir
        self.writer = SummaryWriter(str(log_dir), purge_step=purge_step, flush_secs=3600)

    def write(self, row: dict[str, Any]) -> None:
        step = int(row["frames"])
        for column, tag in COLUMN_TAGS.items():
            value = row.get(column)
            if value is None or value == "":
                continue
            value = float(value)
            if math.isfinite(value):
                self.writer.add_scalar(tag, value, global_step=step)
        self.writer.flush()  # as the row is written: a reader sees it now

    def close(self) -> None:
        self.writer.close()


def board(run_dir: Path, frames_at_start: int) -> Board:
    """The writer for a run starting (or resuming) at `frames_at_start` training frames; a
    no-op unless the switch is on for this job."""
    if not _enabled:
        return Board()
    writer = TensorBoardWriter(Path(run_dir) / _enabled["subdir"], frames_at_start + 1)
    _open.append(writer)
    log.info("tensorboard: %s (tensorboard --logdir %s)", writer.log_dir, Path(run_dir).parent)
    return writer


def close_all() -> None:
    while _open:
        _open.pop().close()


atexit.register(close_all)


def enable(subdir: str = DIR) -> None:
    """Turn the writer on in this process (what the Hydra callback does for its job)."""
    _enabled["subdir"] = subdir


def disable() -> None:
    _enabled.clear()
    close_all()


try:
    from hydra.experimental.callback import Callback
except ImportError:  # pragma: no cover - hydra is a dependency
    # [misc, assignment]: a class rebound to another, which mypy refuses; never run
    Callback = object  # type: ignore[misc,assignment]


class TensorBoardCallback(Callback):
    """conf/logging/tensorboard.yaml's hydra.callbacks entry: on for each job of the
    command."""

    def __init__(self, subdir: str = DIR) -> None:
        self.subdir = subdir

    def on_job_start(self, config: Any, **kwargs: Any) -> None:
        enable(self.subdir)

    def on_job_end(self, config: Any, job_return: Any, **kwargs: Any) -> None:
        disable()
