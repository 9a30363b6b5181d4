"""The run directory: what training writes and the analysis reads, and nothing else.

Files (all written atomically: a temporary file in the same directory, flushed, fsynced and
renamed over the target, so a reader or a crash never sees half a file; a crash mid-write leaves
only the temporary file, `.<name>.<random>.tmp`, which the next start removes):

    .hydra/config.yaml    the resolved config (also overrides.yaml and hydra.yaml)
    run.json              game, ALE id, parameter count, package versions, host, command line
    status.json           {"state": running|finished|failed, "generation", "frames", ...}
    progress.csv          one row per generation, columns PROGRESS_COLUMNS below
    (the kind's)          what the final theta is played with (Kind.policy_files: Atari's
                          es_atari/atari/files.py, MuJoCo's es_atari/mujoco/files.py)
    checkpoints/          ckpt-<generation>.npz and .json (es_atari/core/checkpoint.py)
    theta_final.npy       the final parameters (float32), written when training ends
    eval.json             the final evaluation (es_atari/core/evaluation.py); earlier ones are kept
                          in evaluations/, and eval_episode0.gif is its first episode
    batches.jsonl         es.batch_rule=first_to_finish only: each generation's pairs, replayed
                          by a resume (es_atari/core/batches.py)
    .lock                 the flock of the one training process that holds the directory (its pid)
    <name>.damaged        a file as it was before a start rebuilt it (es_atari/core/rundir.py)

The progress.csv schema is PROGRESS_COLUMNS; docs/run-logs.md is generated from it and a test
keeps the two in step.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import io
import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from es_atari.core import atomic

PROGRESS_FILE = "progress.csv"
STATUS_FILE = "status.json"
RUN_FILE = "run.json"
FINAL_THETA_FILE = "theta_final.npy"
CONFIG_DIR = ".hydra"
CHECKPOINT_DIR = "checkpoints"
EVAL_FILE = "eval.json"
EVAL_ARCHIVE_DIR = "evaluations"
VIDEO_FILE = "eval_episode0.gif"
LOCK_FILE = ".lock"

# name -> meaning. Order is the column order of progress.csv.
PROGRESS_COLUMNS: dict[str, str] = {
    "generation": "generation number, from 0",
    "frames": "cumulative training frames: every emulated frame of every population episode "
    "(no-ops, FIRE and cut-off episodes included; evaluation and VBN-batch frames excluded). "
    "MuJoCo: timesteps of every rollout, evaluation rollouts included (the reference's "
    "TimestepsSoFar); budget.frames counts these",
    "steps": "cumulative training agent steps (policy decisions; 1 step = frame_skip frames); "
    "MuJoCo: equal to frames",
    "episodes": "cumulative training episodes",
    "wall_s": "seconds since training started (set-up before generation 0 excluded)",
    "generation_s": "seconds this generation took, evaluation episodes and update included",
    "frames_per_s": "this generation's training frames / generation_s",
    "pop_return_mean": "mean raw return of this generation's 2n perturbed episodes",
    "pop_return_median": "median of the same",
    "pop_return_max": "maximum of the same",
    "pop_return_min": "minimum of the same",
    "pop_return_std": "standard deviation of the same",
    "pop_length_mean": "mean agent steps of the population episodes",
    "pop_truncated_frac": "fraction of population episodes stopped by the episode cap",
    "eval_return_mean": "mean raw return of the unperturbed theta (no noise) this generation, "
    "before the update, under the same episode cap as the population (so not a full game when "
    "the cap cuts games short); empty when es.eval_episodes is 0",
    "eval_episodes": "evaluation episodes behind eval_return_mean",
    "eval_frames": "cumulative evaluation frames (not counted in frames; MuJoCo: timesteps, "
    "counted in frames)",
    "episode_cap": "agent-step cap that applied to this generation's episodes",
    "update_norm": "L2 norm of the Adam step applied to theta",
    "gradient_norm": "L2 norm of the ES gradient estimate g",
    "theta_norm": "L2 norm of theta after the update",
    "theta_sha256": "sha256 hex digest of theta's float32 bytes after the update "
    "(identical in every replica; checked each generation)",
    "workers": "replicas that evaluated this generation",
    "busy_frac": "time the workers spent on episodes / (workers x generation_s); the rest is "
    "waiting at the generation's end, the update and messaging",
    "worker_failures": "workers that died this generation and were replaced (their tasks dealt "
    "again, the run's parameters unchanged); 0 in rows logged while the column was absent",
    "bytes_per_worker": "bytes a worker sent and received this generation (mean over workers); "
    "scalars only, no parameter vectors",
    "shared_fallbacks": "workers whose part of the update's gradient could not be shared in "
    "memory this generation (/dev/shm full or unwritable: the file on disk, or each such worker "
    "computing the whole gradient; a line says why, once); the parameters are the same either "
    "way; 0 in rows logged while the column was absent",
    "cpu_s": "CPU seconds the workers' processes spent on this generation's episodes "
    "(time.process_time per task, so other load on the cores does not count; the driver's "
    "update and messaging excluded); empty in rows logged while the column was absent",
    "maps": "times this generation's evaluate step dealt tasks and waited for all of them "
    "(barriers across every worker): 1 for Atari and any batch of fixed size; a MuJoCo batch "
    "of the reference's rule takes another only when the first fell short of the minimums; "
    "empty in rows logged while the column was absent",
    "unused_episodes": "training episodes played for this generation's theta beyond its batch "
    "(a MuJoCo map dealt ahead of the rule's minimums): their CPU time is in cpu_s and "
    "busy_frac, their timesteps are not in frames, as in the reference; 0 in rows logged "
    "while the column was absent",
    "pop_length_min": "shortest population episode, agent steps (empty in rows logged while "
    "the column was absent; so are the four below)",
    "pop_length_p10": "10th percentile of the population episodes' agent steps (numpy's linear "
    "interpolation)",
    "pop_length_median": "median of the same",
    "pop_length_p90": "90th percentile of the same",
    "pop_length_max": "longest population episode, agent steps",
    "play_s": "the driver's wall seconds in this generation's evaluate step (tasks dealt, "
    "results gathered); empty in rows logged while the column was absent, as the two below",
    "split_s": "the driver's wall seconds sharing out the gradient (one round to every worker); "
    "0 where the split rides in the tell's call (`backend=ray` with node pools: one round to "
    "each node for both)",
    "tell_s": "the driver's wall seconds in the tell (one round to every worker, each taking "
    "the step; with node pools the split's work too). A checkpoint is written after the "
    "row: its time is in the step of wall_s to the next row, not in generation_s",
    "cut_episodes": "es.batch_rule=first_to_finish: training episodes dealt but cut short or "
    "never played once the batch was full (es_atari/core/batches.py); their CPU time is lost. "
    "0 under the members rule and in rows logged while the column was absent",
}
# the phases of a generation that the driver times (loop.py), in order
PHASE_COLUMNS = ("play_s", "split_s", "tell_s")
# column -> the quantile of the population episodes' lengths it logs (loop.py)
LENGTH_QUANTILES = {
    "pop_length_min": 0.0,
    "pop_length_p10": 0.1,
    "pop_length_median": 0.5,
    "pop_length_p90": 0.9,
    "pop_length_max": 1.0,
}
# Columns that older run directories have and this schema dropped: a resumed old run keeps
# its logged rows (less these columns), so no run directory is refused for its age.
DROPPED_COLUMNS: tuple[str, ...] = ()
# Columns added since some run directories were logged, with the value their rows get on resume
# (worker_failures was dropped on 2026-12-15 and added back the same day: runs logged in
# between lack it, and no worker of theirs was replaced; cpu_s came on 2026-12-24: no CPU time
# was measured before, so those rows leave it empty; shared_fallbacks came on 2026-12-24 too:
# no fallback was counted before; maps and unused_episodes came on 2026-12-25: MuJoCo dealt in
# waves then, whose count was not logged, and every episode played went into the batch; the
# pop_length quantiles came on 2026-12-25 too: only the mean was logged before; the phases'
# times, play_s, split_s and tell_s, came on 2026-12-25 too: they were not timed before;
# cut_episodes came on 2026-12-25 too, with first_to_finish: no episode was cut before).
ADDED_COLUMNS: dict[str, str] = {
    "worker_failures": "0",
    "cpu_s": "",
    "shared_fallbacks": "0",
    "maps": "",
    "unused_episodes": "0",
    **dict.fromkeys(LENGTH_QUANTILES, ""),
    **dict.fromkeys(PHASE_COLUMNS, ""),
    "cut_episodes": "0",
}


class WriteError(OSError):
    """A file of the run directory could not be written: disk full, read-only, permission,
    quota. One line, naming the file (the target, not its temporary file)."""

    def __str__(self) -> str:
        return f"could not write {self.filename}: {self.strerror}"


def _atomic_write(path: Path, data: bytes) -> None:
    try:
        with atomic.replaced(path) as tmp:
            tmp.write_bytes(data)
    except OSError as e:
        if isinstance(e, WriteError):
            raise
        raise WriteError(e.errno, e.strerror or str(e), str(path)) from e


def unwritable(path: Path) -> str | None:
    """Why `path` (a directory, made if missing) cannot be written to, or None if it can."""
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".write-test"
        probe.write_bytes(b"x")
        probe.unlink()
    except OSError as e:
        return e.strerror or str(e)
    return None


def write_bytes(path: Path, data: bytes) -> None:
    _atomic_write(path, data)


def write_text(path: Path, text: str) -> None:
    _atomic_write(path, text.encode())


def write_json(path: Path, obj: Any) -> None:
    _atomic_write(path, (json.dumps(obj, indent=2, sort_keys=False) + "\n").encode())


def read_json(path: Path) -> Any:
    return json.loads(Path(path).read_text())


def save_array(path: Path, array: np.ndarray) -> None:
    buf = io.BytesIO()
    np.save(buf, array, allow_pickle=False)
    _atomic_write(path, buf.getvalue())


class RunDirError(RuntimeError):
    """The run directory cannot be used (it holds another run, or cannot be written)."""


class RunDirBusy(RunDirError):
    """Another training process holds the run directory."""


def is_run_dir(path: Path) -> bool:
    return any((path / name).exists() for name in (PROGRESS_FILE, STATUS_FILE, RUN_FILE))


def leftovers(run_dir: Path) -> list[Path]:
    """The temporary files of writes that never finished (the writer was killed, or its disk
    filled): `.<name>.<random>.tmp` beside their target, and the write probe."""
    found = [run_dir / ".write-test"] if (run_dir / ".write-test").is_file() else []
    for folder in (
        run_dir,
        run_dir / CONFIG_DIR,
        run_dir / CHECKPOINT_DIR,
        run_dir / EVAL_ARCHIVE_DIR,
    ):
        if folder.is_dir():
            found += sorted(
                p for p in folder.glob(atomic.TEMPORARY.format(name="*")) if p.is_file()
            )
    return found


class ProgressLog:
    """progress.csv: written whole once a start (atomically: the kept rows of a resume, in
    this schema), then one row appended a generation, in one write, fsynced.

    Rewriting the file every generation costs what the run has logged so far, each time: a
    cost that grows with the run. An appended row is one write of a few hundred bytes; a
    write cut short (a full disk) is truncated away before the error is raised, and a row cut
    by a crash has no line end, which `read_progress` (a resume) and the analysis drop.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.rows: list[dict[str, Any]] = []
        self._whole = False  # the file holds exactly self.rows, in this schema's columns

    def load(self, keep_below: int) -> None:
        """Continue an existing file, keeping the rows of generations < keep_below.

        Kept rows are carried as the text they were written as: parsing and re-printing floats
        (as pandas does) can change their last digit, and a resume must not alter logged rows.
        They must be whole (read_progress); a damaged row is never kept, or padded to look whole.
        """
        if not self.path.exists():
            return
        logged = read_progress(self.path)
        if len(logged.rows) < keep_below:
            why = f" ({logged.damage})" if logged.damage else ""
            raise RunDirError(f"{self.path} lacks rows before generation {keep_below}{why}")
        self.rows = logged.rows[:keep_below]

    def append(self, row: dict[str, Any]) -> None:
        missing = set(PROGRESS_COLUMNS) - set(row)
        extra = set(row) - set(PROGRESS_COLUMNS)
        if missing or extra:
            raise ValueError(f"progress row: missing {sorted(missing)}, unknown {sorted(extra)}")
        self.rows.append(row)
        if self._whole:
            append_line(self.path, _csv_rows([row], header=False))
        else:
            write_text(self.path, _csv_rows(self.rows, header=True))
            self._whole = True


def _csv_rows(rows: list[dict[str, Any]], header: bool) -> str:
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=list(PROGRESS_COLUMNS), lineterminator="\n")
    if header:
        writer.writeheader()
    writer.writerows(rows)
    return out.getvalue()


def append_line(path: Path, text: str) -> None:
    """`text` (whole lines) added to the end of `path` in one write and fsynced; on an error
    the file is cut back to what it held, so no partial line stays, and a WriteError is raised."""
    data = text.encode()
    try:
        fd = os.open(path, os.O_WRONLY | os.O_APPEND)
    except OSError as e:
        raise WriteError(e.errno, e.strerror or str(e), str(path)) from e
    size = os.fstat(fd).st_size
    try:
        written = os.write(fd, data)
        if written != len(data):
            raise OSError(errno.ENOSPC, f"wrote {written} of {len(data)} bytes")
        os.fsync(fd)
    except OSError as e:
        with contextlib.suppress(OSError):
            os.ftruncate(fd, size)
        raise WriteError(e.errno, e.strerror or str(e), str(path)) from e
    finally:
        os.close(fd)


def logged_generations(run_dir: Path) -> int:
    path = run_dir / PROGRESS_FILE
    if not path.exists():
        return 0
    with path.open() as f:
        return max(sum(1 for _ in f) - 1, 0)  # less the header


@dataclass
class LoggedRows:
    """What progress.csv holds that a resume may keep."""

    rows: list[dict[str, str]] = field(default_factory=list)  # whole, generations 0, 1, ...
    damage: str | None = None  # what is wrong with the row after them; None: nothing
    lines: int = 0  # rows in the file, whole or not


_SHA256 = re.compile(r"[0-9a-f]{64}")


def read_progress(path: Path) -> LoggedRows:
    """The whole rows at the start of progress.csv, and what ends them.

    A row is whole when it ends in a line end (every row is written with one), has the
    header's number of fields, its generation is the next one, and its theta_sha256 is 64 hex
    digits: a row cut short (a copy cut off, a disk that lost the file's tail) fails one of
    these, whatever the byte it was cut at. A header with no line end is damage at generation
    0; a whole header of other columns is a RunDirError (another program's file)."""
    if not path.exists():
        return LoggedRows()
    text = path.read_bytes().decode("utf-8", errors="replace")
    lines = text.split("\n")  # the last element is what follows the last line end
    found_rows = len([x for x in lines[1:-1] if x]) + (1 if lines[-1] else 0)
    expected = list(PROGRESS_COLUMNS)
    header = next(csv.reader([lines[0]]), [])
    found = [c for c in header if c not in DROPPED_COLUMNS]
    absent = {c: v for c, v in ADDED_COLUMNS.items() if c not in found}
    if len(lines) < 2:  # not even the header's line end
        return LoggedRows(damage="its header is cut", lines=found_rows)
    if found != [c for c in expected if c not in absent]:
        raise RunDirError(f"{path} has columns {header}, not this schema's")
    at_sha, at_gen = header.index("theta_sha256"), header.index("generation")
    rows: list[dict[str, str]] = []
    for number, line in enumerate(lines[1:], start=2):
        generation = len(rows)
        ended = number < len(lines)  # a line end follows it
        if not line and not ended:
            break  # the end of the file
        what = f"line {number} (generation {generation})"
        values = next(csv.reader([line]), [])
        if "\ufffd" in line:
            damage = f"{what} holds bytes that are not text"
        elif len(values) != len(header):
            damage = f"{what} has {len(values)} of {len(header)} fields"
        elif not ended:
            damage = f"{what} is cut: it has no line end"
        elif values[at_gen] != str(generation):
            damage = f"{what} is for generation {values[at_gen]!r}"
        elif not _SHA256.fullmatch(values[at_sha]):
            damage = f"{what} has a theta_sha256 of {len(values[at_sha])} characters, not 64"
        else:
            named = dict(zip(header, values, strict=True))
            rows.append({c: named[c] if c not in absent else absent[c] for c in expected})
            continue
        return LoggedRows(rows, damage, found_rows)
    return LoggedRows(rows, None, found_rows)


def schema_markdown() -> str:
    lines = ["| column | meaning |", "| --- | --- |"]
    lines += [f"| `{name}` | {meaning} |" for name, meaning in PROGRESS_COLUMNS.items()]
    return "\n".join(lines) + "\n"
