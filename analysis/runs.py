"""Discover run directories and load what the analysis needs from each."""

from __future__ import annotations

import io
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
import yaml

from es_atari.core.runlog import CONFIG_DIR, EVAL_FILE, PROGRESS_FILE, RUN_FILE, STATUS_FILE

# The resolved config a run started with, in its CONFIG_DIR; a resume adds resumed-*.yaml beside it.
CONFIG_FILE = "config.yaml"
STALE_AFTER_S = 3600.0  # a "running" run silent for longer is shown as stale
# Budgets that exist to show the pipeline works (conf/budget/smoke.yaml: 3 generations,
# a shortened evaluation; a kind's own is <kind>_smoke, as mujoco_smoke.yaml): their runs are
# never results, whatever their eval.json says.
PIPELINE_BUDGET = "smoke"


def is_pipeline_budget(budget: str) -> bool:
    return budget == PIPELINE_BUDGET or budget.endswith(f"_{PIPELINE_BUDGET}")


# What a run counts as in the report (Run.role).
RESULT = "result"  # a Table 2 evaluation (eval.json, protocol.table2): counted everywhere
PROVISIONAL = "provisional"  # no eval.json yet: shown in Table 2, marked, never counted
PIPELINE = "pipeline check"  # smoke budget or shortened evaluation: its own section only


@dataclass
class Run:
    path: Path
    game: str  # as the run's config names it
    seed: int
    budget: str
    backend: str
    workers: int | None
    state: str  # finished | running | stale | interrupted | failed | unknown
    progress: pd.DataFrame = field(repr=False)
    evaluation: dict[str, Any] | None = field(default=None, repr=False)
    info: dict[str, Any] = field(default_factory=dict, repr=False)
    config: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def kind(self) -> str:
        """ "mujoco" for a MuJoCo run (its saved env.kind; Table 1), else "atari" (Table 2)."""
        return str((self.config.get("env") or {}).get("kind") or "atari")

    @property
    def frames(self) -> int:
        return int(self.progress["frames"].iloc[-1]) if len(self.progress) else 0

    @property
    def hours(self) -> float:
        return float(self.progress["wall_s"].iloc[-1]) / 3600 if len(self.progress) else 0.0

    @property
    def score_frames(self) -> int:
        """The training frames behind the score: those of the evaluated theta (eval.json's
        training_frames; a run extended after its evaluation has more), else the run's."""
        if self.evaluation is not None and self.evaluation.get("training_frames") is not None:
            return int(self.evaluation["training_frames"])
        return self.frames

    @property
    def table2_protocol(self) -> bool:
        return bool((self.evaluation or {}).get("protocol", {}).get("table2"))

    @property
    def role(self) -> str:
        return self.role_and_reason()[0]

    def role_and_reason(self) -> tuple[str, str]:
        """RESULT, PROVISIONAL or PIPELINE, and why, in words for the report."""
        if is_pipeline_budget(self.budget):
            return PIPELINE, f"{self.budget} budget: a pipeline check, not a learning run"
        if self.evaluation is not None:
            if self.table2_protocol:
                return RESULT, "Table 2 evaluation"
            if "table2" not in self.evaluation.get("protocol", {}):
                return PIPELINE, "eval.json records no protocol: not known to be Table 2's"
            return PIPELINE, "evaluation under a shortened protocol (eval.json protocol.table2)"
        return PROVISIONAL, "no Table 2 evaluation yet"

    def score(self) -> tuple[float | None, str]:
        """The Table 2 score: eval.json's mean, else the last logged eval_return_mean."""
        if self.evaluation is not None:
            if self.evaluation.get("protocol", {}).get("table2"):
                return float(self.evaluation["mean"]), "eval.json"
            return float(self.evaluation["mean"]), "eval.json (shortened protocol)"
        logged = self.progress["eval_return_mean"].dropna() if len(self.progress) else []
        if len(logged):
            return float(logged.iloc[-1]), "last logged eval"
        return None, "none"


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def is_run_dir(path: Path) -> bool:
    return (path / CONFIG_DIR / CONFIG_FILE).is_file() and (
        (path / PROGRESS_FILE).is_file() or (path / STATUS_FILE).is_file()
    )


def discover(paths: list[Path]) -> list[Path]:
    """Every run directory at or under `paths`, sorted."""
    found: set[Path] = set()
    for root in paths:
        root = Path(root)
        if is_run_dir(root):
            found.add(root.resolve())
        for config in root.rglob(f"{CONFIG_DIR}/{CONFIG_FILE}"):
            if is_run_dir(config.parent.parent):
                found.add(config.parent.parent.resolve())
    return sorted(found)


def _config_in_force(path: Path) -> Path:
    """The config the run ended under: that of its last resume (a resume may extend the budget,
    or change keys with resume.allow_config_change), else the one it started with."""
    resumed = sorted((path / CONFIG_DIR).glob("resumed-*.yaml"))  # resumed-YYYYmmdd-HHMMSS.yaml
    return resumed[-1] if resumed else path / CONFIG_DIR / CONFIG_FILE


def read_whole_rows(path: Path) -> pd.DataFrame:
    """progress.csv's rows that end in a line end: the writer appends a row in one write, and a
    row a crash cut short (no line end) is no row (docs/run-logs.md)."""
    text = path.read_text(encoding="utf-8", errors="replace")
    whole = text[: text.rfind("\n") + 1]
    return pd.read_csv(io.StringIO(whole), dtype={"theta_sha256": str})


def load_run(path: Path) -> Run:
    config = yaml.safe_load(_config_in_force(path).read_text()) or {}
    status = _read_json(path / STATUS_FILE) or {}
    try:
        progress = read_whole_rows(path / PROGRESS_FILE)
    except (FileNotFoundError, pd.errors.EmptyDataError):
        progress = pd.DataFrame(
            columns=["generation", "frames", "wall_s", "eval_return_mean", "pop_return_mean"]
        )
    state = str(status.get("state", "unknown"))
    if state == "running" and time.time() - float(status.get("updated", 0) or 0) > STALE_AFTER_S:
        state = "stale"
    return Run(
        path=path,
        game=str(config.get("game", "?")),
        seed=int(config.get("seed", -1)),
        budget=str(config.get("budget", {}).get("name", "?")),
        backend=str(config.get("backend", {}).get("name", "?")),
        workers=config.get("backend", {}).get("workers"),
        state=state,
        progress=progress,
        evaluation=_read_json(path / EVAL_FILE),
        info=_read_json(path / RUN_FILE) or {},
        config=config,
    )


def load_runs(paths: list[Path]) -> list[Run]:
    return [load_run(p) for p in discover(paths)]


def select(runs: list[Run]) -> list[Run]:
    """The runs behind Table 2's columns of ours: pipeline checks left out, then one run per game,
    budget and seed (when a seed appears twice: a result before a provisional score, then the
    most training frames behind the score), sorted by game, budget and seed."""
    from analysis.reference import paper_name

    best: dict[tuple[str, str, int], Run] = {}
    for run in runs:
        if run.role == PIPELINE:
            continue
        k = (paper_name(run.game) or run.game, run.budget, run.seed)
        rank = (run.role == RESULT, run.score_frames)
        if k not in best or rank > (best[k].role == RESULT, best[k].score_frames):
            best[k] = run
    return [best[k] for k in sorted(best)]


def pipeline_checks(runs: list[Run]) -> list[Run]:
    """The runs that show the pipeline works and are no result (Run.role == PIPELINE)."""
    return [run for run in runs if run.role == PIPELINE]
