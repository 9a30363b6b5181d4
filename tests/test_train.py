"""End to end at the smoke budget: determinism across backends, the run log, refusals."""

from __future__ import annotations

import subprocess

import numpy as np
import pandas as pd
import pytest
from omegaconf import OmegaConf

from es_atari.atari import files as atari_files
from es_atari.atari.kind import generation_tasks
from es_atari.core import checkpoint, runlog
from es_atari.core.confdir import CONF_DIR
from es_atari.core.loop import train

from .conftest import ROOT, made_once, make_config, python_m

SMOKE = ("budget=smoke", "game=Pong", "seed=0")


def run(tmp_path, name, *overrides):
    return train(make_config(*SMOKE, *overrides), tmp_path / name)


BACKENDS = {
    "serial": ("backend=serial",),
    "pool1": ("backend=pool", "backend.workers=1"),
    "pool2": ("backend=pool", "backend.workers=2"),
}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The smoke run on each backend, once for all of the session's workers."""

    def each(tmp):
        for name, overrides in BACKENDS.items():
            run(tmp, name, *overrides)

    tmp = made_once(tmp_path_factory, "train-runs", each)
    return {name: tmp / name for name in BACKENDS}


@pytest.mark.slow
def test_theta_identical_across_backends_and_worker_counts(runs):
    shas = {
        name: pd.read_csv(d / runlog.PROGRESS_FILE)["theta_sha256"].tolist()
        for name, d in runs.items()
    }
    assert len(shas["serial"]) == 3
    assert shas["serial"] == shas["pool1"] == shas["pool2"]
    assert len(set(shas["serial"])) == 3  # theta moved every generation
    finals = [np.load(d / runlog.FINAL_THETA_FILE) for d in runs.values()]
    assert all(np.array_equal(finals[0], f) for f in finals[1:])


@pytest.mark.slow
def test_progress_log_schema_and_counts(runs):
    d = runs["pool2"]
    df = pd.read_csv(d / runlog.PROGRESS_FILE)
    assert list(df.columns) == list(runlog.PROGRESS_COLUMNS)
    assert df["generation"].tolist() == [0, 1, 2]
    assert (df["episodes"] == 8 * (df["generation"] + 1)).all()
    per_gen = df["frames"].diff().fillna(df["frames"].iloc[0])
    steps = df["steps"].diff().fillna(df["steps"].iloc[0])
    # at most a 150-step cap, 4 frames per step, plus no-ops (<= 30) and FIRE (4) per episode
    assert (steps <= 8 * 150).all() and (per_gen <= steps * 4 + 8 * 34).all()
    assert (per_gen >= steps * 4).all()
    quantiles = df[list(runlog.LENGTH_QUANTILES)]  # min, p10, median, p90, max: in order
    assert (quantiles.diff(axis=1).iloc[:, 1:] >= 0).all().all()
    assert (quantiles["pop_length_max"] <= df["episode_cap"]).all()
    assert (quantiles["pop_length_min"] <= df["pop_length_mean"]).all()
    assert (df["pop_length_mean"] <= quantiles["pop_length_max"]).all()
    assert (quantiles["pop_length_median"] * 4 <= steps).all()  # 8 episodes, 4 at least it
    assert df["eval_frames"].is_monotonic_increasing and df["eval_episodes"].eq(1).all()
    assert df["theta_sha256"].str.fullmatch("[0-9a-f]{64}").all()
    assert (df["bytes_per_worker"] < 20_000).all()  # scalars only: a parameter vector is 4 MB
    theta = np.load(d / runlog.FINAL_THETA_FILE)
    import hashlib

    assert hashlib.sha256(theta.tobytes()).hexdigest() == df["theta_sha256"].iloc[-1]
    status = runlog.read_json(d / runlog.STATUS_FILE)
    assert status["state"] == "finished" and status["frames"] == df["frames"].iloc[-1]
    meta = runlog.read_json(d / runlog.RUN_FILE)
    assert meta["n_params"] == 1_005_670 and meta["ale_id"] == "ALE/Pong-v5"
    assert (d / ".hydra" / "config.yaml").exists()
    assert atari_files.load_reference_batch(d / atari_files.REFERENCE_BATCH_FILE).shape == (
        128,
        4,
        84,
        84,
    )


def test_schema_documented():
    doc = (ROOT / "docs" / "run-logs.md").read_text()
    assert runlog.schema_markdown() in doc


def test_every_budget_composes_and_validates():
    from omegaconf import OmegaConf

    from es_atari.core.validation import validate

    for budget in ("smoke", "local", "paper"):
        cfg = make_config(f"budget={budget}")
        assert validate(OmegaConf.to_object(cfg)).name == "Pong"
    paper = make_config("budget=paper")
    assert paper.budget.frames == 1_000_000_000 and paper.es.population == 5000
    assert paper.es.noise.size == 250_000_000 and paper.es.sigma == 0.02


def cli(*args, cwd=ROOT):
    return python_m("es_atari", *args, timeout=120, cwd=cwd)


@pytest.mark.parametrize(
    "override, needle",
    [
        ("es.sigma=0", "es.sigma=0.0 is invalid"),
        ("es.population=7", "es.population=7 is invalid"),
        ("es.population=-2", "es.population=-2 is invalid"),
        ("backend.workers=0", "backend.workers=0 is invalid"),
        ("game=Pongg", "'Pong'"),
        ("es.rank_ties=dense", "valid: average, ordinal"),
        ("es.pair_starts=both", "valid: independent, shared"),
        (
            "budget=foo",
            "Available options in 'budget': "
            + "; ".join(sorted(p.stem for p in (CONF_DIR / "budget").glob("*.yaml"))),
        ),
        ("es.sigmaa=1", "Key 'sigmaa' not in 'ESConfig'"),
        ("es.sigma=abc", "'abc' of type 'str' could not be converted to Float"),
        ("es.sigma=nan", "es.sigma=nan is invalid; valid: a finite number, > 0"),
        ("es.learning_rate=inf", "es.learning_rate=inf is invalid; valid: a finite number"),
        ("es.l2=-0.1", "es.l2=-0.1 is invalid; valid: a finite number, >= 0"),
        ("es.episode_cap.ratio=-inf", "es.episode_cap.ratio=-inf is invalid"),
        ("policy.vbn_epsilon=nan", "policy.vbn_epsilon=nan is invalid"),
        ("seed=-1", "seed=-1 is invalid; valid: an integer >= 0"),
        ("es.noise.seed=4294967296", "es.noise.seed=4294967296 is invalid; valid: an integer in"),
        ("budget.frames=-5", "budget.frames=-5 is invalid"),
        ("checkpoint.every=0", "checkpoint.every=0 is invalid"),
        ("evaluate.episodes=0", "evaluate.episodes=0 is invalid"),
    ],
)
def test_bad_values_refused_in_one_line(tmp_path, override, needle):
    out = cli("budget=smoke", override, f"hydra.run.dir={tmp_path / 'r'}")
    assert out.returncode == 2
    assert needle in out.stderr
    assert "Traceback" not in out.stderr + out.stdout
    errors = [line for line in out.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1
    assert not (tmp_path / "r").exists()  # a refused command leaves nothing behind


def test_an_override_hydra_cannot_read_is_named_with_the_quoted_form_that_it_can(tmp_path):
    """A sweep job's directory ends in seed=<n>; unquoted, Hydra's grammar refuses it."""
    import shlex

    from hydra.core.override_parser.overrides_parser import OverridesParser

    run_dir = tmp_path / "Pong" / "seed=0"
    out = cli("budget=smoke", f"hydra.run.dir={run_dir}")
    assert out.returncode == 2 and "Traceback" not in out.stderr
    (line,) = out.stderr.strip().splitlines()
    assert line.startswith(f"error: Hydra cannot read the override 'hydra.run.dir={run_dir}'")
    suggested = shlex.split(line.rsplit("quote its value: ", 1)[1])
    (override,) = OverridesParser.create().parse_overrides(suggested)
    assert override.value() == str(run_dir)
    assert not run_dir.exists() and not (tmp_path / "Pong").exists()


def _noops(*overrides):
    cfg = OmegaConf.to_object(make_config(*SMOKE, *overrides))
    indices = np.arange(cfg.es.population // 2)
    tasks = generation_tasks(cfg, generation=3, indices=indices, step_cap=100)
    return [t.noops for t in tasks if t.member >= 0], [t.noops for t in tasks if t.member < 0]


def test_shared_pair_starts_give_both_members_of_a_pair_one_start():
    overrides = ("es.population=40", "es.eval_episodes=2")
    independent, eval_independent = _noops(*overrides, "es.pair_starts=independent")
    shared, eval_shared = _noops(*overrides, "es.pair_starts=shared")
    assert shared[0::2] == shared[1::2] == independent[0::2]  # the pair takes its + draw
    assert independent[0::2] != independent[1::2]  # per member otherwise (40 draws of 1..30)
    assert eval_shared == eval_independent  # the unperturbed episodes are untouched


def test_run_made_before_pair_starts_existed_is_the_same_run():
    new = OmegaConf.to_container(make_config(*SMOKE), resolve=True)
    old = {**new, "es": {k: v for k, v in new["es"].items() if k != "pair_starts"}}
    assert checkpoint.config_differences(old, new) == []
    assert checkpoint.config_hash(old) == checkpoint.config_hash(new)
    shared = {**new, "es": {**new["es"], "pair_starts": "shared"}}
    assert checkpoint.config_differences(old, shared) == [
        "es.pair_starts: 'independent' -> 'shared'"
    ]


def test_existing_run_directory_is_never_overwritten(tmp_path):
    d = tmp_path / "run"
    d.mkdir()
    (d / runlog.PROGRESS_FILE).write_text("generation\n0\n")
    (d / ".hydra").mkdir()
    (d / ".hydra" / "config.yaml").write_text("precious: true\n")
    out = cli("budget=smoke", f"hydra.run.dir={d}")
    assert out.returncode == 2 and "nothing was changed" in out.stderr
    assert (d / runlog.PROGRESS_FILE).read_text() == "generation\n0\n"
    assert (d / ".hydra" / "config.yaml").read_text() == "precious: true\n"


def test_make_reproduce_writes_where_no_committed_run_is_in_its_way():
    """On a fresh clone `make reproduce` must train: its default run directory may hold no
    committed run (a finished one would be "not retrained"), and the user's runs there stay out
    of git. The project's own runs are committed under runs/results/."""
    if subprocess.run(["git", "-C", ROOT, "rev-parse"], capture_output=True).returncode:
        pytest.skip("not a git checkout")
    makefile = (ROOT / "Makefile").read_text()
    (default,) = [
        line.split("?=", 1)[1].strip()
        for line in makefile.splitlines()
        if line.startswith("RUN_DIR ")
    ]
    budgets = sorted(p.stem for p in (CONF_DIR / "budget").glob("*.yaml"))
    assert "local" in budgets, budgets  # the Makefile's default BUDGET
    for budget in budgets:
        run_dir = (
            default.replace("$(BUDGET)", budget)
            .replace("$(GAME_SLUG)", "Pong")
            .replace("$(SEED)", "0")
        )
        assert "$(" not in run_dir, run_dir
        top = "/".join(run_dir.split("/")[:2])  # runs/<budget>
        git = ["git", "-C", ROOT]
        tracked = subprocess.run([*git, "ls-files", top], capture_output=True, text=True)
        assert tracked.stdout == "", f"committed files under {top}: {tracked.stdout[:200]}"
        ignored = subprocess.run([*git, "check-ignore", "-q", f"{run_dir}/progress.csv"])
        assert ignored.returncode == 0, f"{run_dir} is not git-ignored"


def test_the_atari_benchmark_names_another_kinds_in_one_line(capsys):
    from es_atari import bench

    assert bench.main(["kind=mujoco"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "kind=mujoco is not for this benchmark" in err, err
    assert "make bench-mujoco TASK=" in err
