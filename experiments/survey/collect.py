"""Copy each finished survey game from the sweep directory into runs/results/survey and commit it.

What a game brings: its logs, config and evaluation (progress.csv, run.json, status.json,
train.log, eval.json, .hydra/ and any earlier evaluations/), never checkpoints. Its trained
policy (theta_final.npy and the VBN reference batch) comes too when the game is clearly above
random play (analysis/tables.py `above_random`, the report's test) and either beats the paper's
ES or reaches at least half of its gain over random play, at most MAX_POLICIES games in all
(about 4 MB each).

    .venv/bin/python -m experiments.survey.collect SURVEY_DIR [--watch SECONDS] [--no-commit]

Only the copied paths are committed (`git commit -- PATH`), so other work in the checkout is
left as it is.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

from analysis.runs import load_runs
from analysis.tables import above_random, ours_column, table2

ROOT = Path(__file__).resolve().parents[2]
RESULTS = ROOT / "runs/results/survey"
LOGS = ("progress.csv", "run.json", "status.json", "train.log", "eval.json")
LOG_DIRS = (".hydra", "evaluations")  # the config in force (and each resume's); earlier evals
POLICY = ("theta_final.npy", "vbn_reference.npz")
BUDGET = "survey"  # conf/budget/survey.yaml budget.name: the column of ours the game is in
MAX_POLICIES = 6
MIN_SHARE = 0.5


def finished_games(survey_dir: Path) -> list[Path]:
    """The run directories (<Game>/seed=0) whose training finished with its evaluation written."""
    done = []
    for status in sorted(survey_dir.glob("*/seed=*/status.json")):
        run_dir = status.parent
        if (
            json.loads(status.read_text()).get("state") == "finished"
            and (run_dir / "eval.json").exists()
        ):
            done.append(run_dir)
    return done


def keeps_policy(run_dir: Path) -> tuple[bool, str]:
    """Whether the game's policy is kept, and the figures that decided it, in words."""
    runs = load_runs([run_dir])
    table = table2(runs)
    row = above_random(runs, table).iloc[0]
    game_row = table.set_index("game").loc[row["game"]]
    share = float(game_row[f"{ours_column(BUDGET)}_share_of_paper_es"])
    others = [
        p for p in RESULTS.glob(f"*/seed=*/{POLICY[0]}") if p.parent.resolve() != run_dir.resolve()
    ]
    kept = len(others)  # this game's own policy, once copied, does not count against it
    keep = bool(
        row["above_random"]
        and (row["beats_paper_es"] or share >= MIN_SHARE)
        and kept < MAX_POLICIES
    )
    words = (
        f"{row['game']}: mean {row['mean']:.1f}, p {row['p_value']:.3g}, share {share:.1%}, "
        f"beats {bool(row['beats_paper_es'])}, keep {keep}"
    )
    return keep, words


def git(*args: str) -> None:
    subprocess.run(["git", *args], cwd=ROOT, check=True)


def collect(run_dir: Path, commit: bool) -> bool:
    """Copy one finished game; False if it is already in runs/results/survey."""
    dest = RESULTS / run_dir.parent.name / run_dir.name
    if (dest / "eval.json").exists():
        return False
    dest.mkdir(parents=True, exist_ok=True)
    for name in LOGS:
        shutil.copy2(run_dir / name, dest / name)
    for name in LOG_DIRS:
        if (run_dir / name).is_dir():
            shutil.copytree(run_dir / name, dest / name, dirs_exist_ok=True)
    evaluation = json.loads((run_dir / "eval.json").read_text())
    title = (
        f"Survey: {run_dir.parent.name} at budget=survey, {run_dir.name.replace('=', ' ')}: "
        f"{evaluation['mean']:.1f} +- {evaluation['std']:.1f} over "
        f"{len(evaluation['scores'])} episodes"
    )
    print(title, flush=True)
    if commit:
        git("add", "--", str(dest))
        git("commit", "-q", "-m", title, "--", str(dest))
    keep, words = keeps_policy(dest)
    print(words, flush=True)
    if keep:
        for name in POLICY:
            shutil.copy2(run_dir / name, dest / name)
        if commit:
            paths = [str(dest / name) for name in POLICY]
            git("add", "--", *paths)
            message = (
                f"Survey: {run_dir.parent.name}'s trained policy ({', '.join(POLICY)}): {words}"
            )
            git("commit", "-q", "-m", message, "--", *paths)
    return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("survey_dir", type=Path)
    parser.add_argument("--watch", type=float, default=0, help="poll every SECONDS, forever")
    parser.add_argument("--no-commit", action="store_true")
    args = parser.parse_args(argv)
    if not args.survey_dir.is_dir():
        print(f"error: no such sweep directory: {args.survey_dir}", file=sys.stderr)
        return 2
    while True:
        for run_dir in finished_games(args.survey_dir):
            collect(run_dir, commit=not args.no_commit)
        if not args.watch:
            return 0
        time.sleep(args.watch)


if __name__ == "__main__":
    sys.exit(main())
