"""Discover run directories and load what the analysis needs from each."""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
import yaml

STALE_AFTER_S = 3600.0  # a "running" run silent for longer is shown as stale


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
    def frames(self) -> int:
        return int(self.progress["frames"].iloc[-1]) if len(self.progress) else 0

    @property
    def hours(self) -> float:
        return float(self.progress["wall_s"].iloc[-1]) / 3600 if len(self.progress) else 0.0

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
    return (path / ".hydra" / "config.yaml").is_file() and (
        (path / "progress.csv").is_file() or (path / "status.json").is_file()
    )


def discover(paths: list[Path]) -> list[Path]:
    """Every run directory at or under `paths`, sorted."""
    found: set[Path] = set()
    for root in paths:
        root = Path(root)
        if is_run_dir(root):
            found.add(root.resolve())
        for config in root.rglob(".hydra/config.yaml"):
            if is_run_dir(config.parent.parent):
                found.add(config.parent.parent.resolve())
    return sorted(found)


def _config_in_force(path: Path) -> Path:
    """The config the run ended under: that of its last resume (a resume may extend the budget,
    or change keys with resume.allow_config_change), else the one it started with."""
    resumed = sorted((path / ".hydra").glob("resumed-*.yaml"))  # resumed-YYYYmmdd-HHMMSS.yaml
    return resumed[-1] if resumed else path / ".hydra" / "config.yaml"


def load_run(path: Path) -> Run:
    config = yaml.safe_load(_config_in_force(path).read_text()) or {}
    status = _read_json(path / "status.json") or {}
    try:
        progress = pd.read_csv(path / "progress.csv", dtype={"theta_sha256": str})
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
        evaluation=_read_json(path / "eval.json"),
        info=_read_json(path / "run.json") or {},
        config=config,
    )


def load_runs(paths: list[Path]) -> list[Run]:
    return [load_run(p) for p in discover(paths)]


def select(runs: list[Run]) -> list[Run]:
    """The runs behind a game's Table 2 row and curves: those of its largest budget (most mean
    training frames), one per seed (the one with most frames when a seed appears twice)."""
    from analysis.reference import paper_name

    best: dict[tuple[str, str, int], Run] = {}
    for run in runs:
        k = (paper_name(run.game) or run.game, run.budget, run.seed)
        if k not in best or run.frames > best[k].frames:
            best[k] = run
    by_budget: dict[tuple[str, str], list[Run]] = {}
    for (game, budget, _), run in best.items():
        by_budget.setdefault((game, budget), []).append(run)
    chosen: dict[str, list[Run]] = {}
    for (game, _), group in by_budget.items():
        mean_frames = sum(r.frames for r in group) / len(group)
        if game not in chosen or mean_frames > sum(r.frames for r in chosen[game]) / len(
            chosen[game]
        ):
            chosen[game] = group
    return [run for game in sorted(chosen) for run in sorted(chosen[game], key=lambda r: r.seed)]
