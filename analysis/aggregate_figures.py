"""rliable's own figures of the aggregates: interval estimates (median, IQM, mean, optimality gap)
and performance profiles, per budget, ours beside the paper's ES on the same games. The numbers
are aggregates.aggregate_with_ci's and aggregates.performance_profile's (bootstrap over games and
runs), so the figures and the tables agree."""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from analysis import aggregates, tables
from analysis.reference import PAPER_COLUMNS

# The same figure gives the same SVG bytes: no date, fixed element ids (a regenerated report
# changes only where its numbers do).
matplotlib.rcParams["svg.hashsalt"] = "es-atari"

METRIC_LABELS = {
    "median": "Median",
    "iqm": "IQM",
    "mean": "Mean",
    "optimality_gap": "Optimality Gap",
}
XLABEL = "human-normalised score (no-op Random/Human pair)"


def stem(budget: str) -> str:
    """A file-name-safe budget name."""
    return re.sub(r"[^A-Za-z0-9._-]", "_", budget)


def labels(budget: str) -> tuple[str, str]:
    return (
        f"ES (ours, {budget})",
        f"{PAPER_COLUMNS[tables.PAPER_ES][0]} (paper, 1e9 frames), same games",
    )


def write_aggregate_figures(
    runs: list, aggregate: dict[str, dict], out: Path, reps: int, seed: int = 0
) -> dict[str, list[Path]]:
    """Per budget with intervals (enough games): aggregates_<budget> and profile_<budget>, PNG
    and SVG. Returns the paths written, by budget."""
    from rliable import plot_utils

    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, list[Path]] = {}
    results = aggregates.normalised_results(runs)
    for budget, agg in aggregate.items():
        if agg["interval"] is None:
            continue
        ours_label, paper_label = labels(budget)
        estimates = {ours_label: agg, paper_label: agg["paper_es_same_games"]}
        point = {k: np.array([v[m]["value"] for m in METRIC_LABELS]) for k, v in estimates.items()}
        interval = {
            k: np.array([[v[m]["ci95"][i] for m in METRIC_LABELS] for i in (0, 1)])
            for k, v in estimates.items()
        }
        fig, _ = plot_utils.plot_interval_estimates(
            point,
            interval,
            metric_names=list(METRIC_LABELS.values()),
            algorithms=[ours_label, paper_label],
            xlabel=XLABEL,
            subfigure_width=3.6,
            row_height=0.6,
            xlabel_y_coordinate=-0.3,
        )
        fig.suptitle(
            f"{budget}: {len(agg['games'])} games; {aggregates.INTERVAL_METHOD}",
            fontsize=13,
            y=1.35,
        )
        paths = _save(fig, out / f"aggregates_{stem(budget)}")

        per_game = {ours_label: list(results[budget].values())}
        per_game[paper_label] = list(aggregates.paper_es_normalised(agg["games"]).values())
        top = max(max(v.mean() for v in games) for games in per_game.values())
        taus = np.linspace(0.0, max(1.0, top) * 1.05, 101)
        profiles, cis = {}, {}
        for label, games in per_game.items():
            rng = np.random.default_rng(seed)
            profiles[label], cis[label] = aggregates.performance_profile(games, taus, reps, rng)
        fig, ax = plt.subplots(figsize=(7, 4.2))
        plot_utils.plot_performance_profiles(
            profiles,
            taus,
            performance_profile_cis=cis,
            ax=ax,
            xlabel=r"human-normalised score ($\tau$)",
            ylabel=r"fraction of games with score $> \tau$",
        )
        ax.legend(fontsize=8, loc="upper right")
        ax.set_title(f"{budget}: performance profile, {aggregates.INTERVAL_METHOD}", fontsize=9)
        fig.tight_layout()
        written[budget] = [*paths, *_save(fig, out / f"profile_{stem(budget)}")]
    return written


def _save(fig, path_stem: Path) -> list[Path]:
    # not with_suffix: a budget name may hold a dot (l2-0.05)
    paths = [path_stem.parent / f"{path_stem.name}.{ext}" for ext in ("png", "svg")]
    fig.savefig(paths[0], dpi=110, bbox_inches="tight")
    fig.savefig(paths[1], bbox_inches="tight", metadata={"Date": None})
    plt.close(fig)
    return paths
