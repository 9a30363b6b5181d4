"""The classic-control kind (es_atari/classic/) through everything a kind passes through: the
command line's `kind=classic`, serial, pool and Ray with one theta, a checkpoint and a resume
bit for bit, the evaluation of the final theta and of a checkpoint, TensorBoard, and the
report's section of its own. It was added as a package, its conf files, this file and one
registration line: nothing here reaches into the core or another kind."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from es_atari.classic.env import make_env, make_policy, run_episode
from es_atari.classic.tasks import TASKS
from es_atari.core import runlog
from es_atari.core.config import to_config
from es_atari.core.loop import train
from es_atari.core.validation import validate

from .conftest import ROOT, make_config, python_m, shas
from .test_ray import in_namespace, loopback_cluster, needs_cluster

CLASSIC = ("kind=classic", "budget=classic_smoke", "game=CartPole", "seed=0")
SMOKE = (*CLASSIC, "es.calc_obstat_prob=0.5")  # statistics that move in 3 short generations


def cli(*args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "es_atari", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        timeout=timeout,
    )


@pytest.fixture(scope="module")
def serial(tmp_path_factory) -> Path:
    return train(make_config(*SMOKE, "backend=serial"), tmp_path_factory.mktemp("c") / "serial")


def test_kind_classic_chooses_every_group_and_the_tasks_sizes_need_no_env():
    config = to_config(make_config("kind=classic", "game=cartpole-v1"))
    assert validate(config).name == "CartPole"
    assert (config.env.kind, config.policy.name, config.budget.name) == (
        "classic",
        "classic_mlp",
        "classic",
    )
    for task in TASKS.values():  # the task table's sizes are gymnasium's
        with make_env(task, None) as env:
            assert env.observation_space.shape == (task.ob_dim,)
            space = env.action_space
            assert (getattr(space, "n", None) or space.shape[0]) == task.ac_dim


def test_a_classic_task_without_the_kind_names_the_kind_in_one_line():
    out = cli("game=CartPole", "budget=smoke")
    assert out.returncode == 2 and "Traceback" not in out.stderr
    (line,) = out.stderr.strip().splitlines()
    assert "kind=classic" in line, line


def test_an_episode_is_a_function_of_theta_the_normalisation_and_the_stream():
    from es_atari.blocks.obstat import ObStat

    task = TASKS["Pendulum"]
    policy = make_policy(task, (8,))
    theta = policy.init(3)
    norm = ObStat.initial(task.ob_dim).normalization()
    with make_env(task, None) as env:
        one, two = (
            run_episode(env, task, policy, theta, norm, np.random.default_rng(5), action_noise=0.1)
            for _ in range(2)
        )
    assert one == two and one.steps == 200 and one.truncated


@pytest.mark.slow
def test_serial_pool_and_a_resume_give_one_theta_and_the_run_evaluates(serial, tmp_path):
    pool = train(make_config(*SMOKE, "backend=pool", "backend.workers=2"), tmp_path / "pool")
    train(make_config(*SMOKE, "backend=serial", "budget.generations=1"), tmp_path / "resumed")
    resumed = train(make_config(*SMOKE, "backend=pool", "backend.workers=2"), tmp_path / "resumed")
    assert len(shas(serial)) == 3 and shas(pool) == shas(serial) == shas(resumed)
    for run in (pool, resumed):
        assert (run / "obstat_final.json").read_text() == (serial / "obstat_final.json").read_text()
        assert np.array_equal(np.load(run / "theta_final.npy"), np.load(serial / "theta_final.npy"))
    report = runlog.read_json(serial / runlog.EVAL_FILE)
    assert (report["kind"], report["unit"], len(report["scores"])) == ("classic", "timesteps", 2)
    # a checkpoint's evaluation: outside the run directory, with the statistics it goes with
    out = python_m("es_atari.evaluate", str(serial), "evaluate.checkpoint=1")
    assert out.returncode == 0 and "timesteps" in out.stdout, out.stderr[-2000:]
    assert (serial.parent / "serial.eval" / "ckpt-000001" / "checkpoint_eval.json").exists()
    video = python_m("es_atari.evaluate", str(serial), "evaluate.video=true")
    assert video.returncode == 2 and video.stderr.count("\n") == 1
    assert "evaluate.video=true is invalid for kind=classic" in video.stderr


@pytest.mark.slow
def test_the_command_line_writes_tensorboard_curves_and_the_report_has_the_kind(serial, tmp_path):
    pytest.importorskip("tensorboard")
    from .test_tensorboard import scalars

    run_dir = tmp_path / "runs" / "CartPole"
    out = cli(*SMOKE, "+logging=tensorboard", f"hydra.run.dir={run_dir}")
    assert out.returncode == 0, out.stderr[-2000:]
    curves = scalars(run_dir / "tensorboard")
    assert [step for step, _ in curves["returns/eval_return_mean"]] == pd.read_csv(
        run_dir / runlog.PROGRESS_FILE
    )["frames"].tolist()
    report = python_m("analysis", str(tmp_path / "runs"), "--out", str(tmp_path / "report"))
    assert report.returncode == 0, report.stderr[-2000:]
    page = (tmp_path / "report" / "README.md").read_text()
    assert "### kind=classic" in page and "figures/kind_classic.png" in page
    table = pd.read_csv(tmp_path / "report" / "kind_classic.csv")
    assert table["game"].tolist() == ["CartPole"] and table["timesteps"].iloc[0] > 0
    # not filed under Atari's Table 2 or its runs
    assert "No Atari runs; the other runs are in Other kinds below" in page
    assert "CartPole" not in (tmp_path / "report" / "table2.csv").read_text()


@needs_cluster
@pytest.mark.slow
def test_a_classic_run_on_a_two_node_ray_cluster_matches_serial(serial, tmp_path):
    run_dir = tmp_path / "ray"
    out = in_namespace("tests.test_classic", "ray", str(run_dir))
    assert shas(run_dir) == shas(serial), out.stdout[-2000:]
    df = pd.read_csv(run_dir / runlog.PROGRESS_FILE)
    assert (df["workers"] == 2).all()


def main(run_dir: str) -> None:
    """Inside the namespace: the smoke run on a head and a node of 1 CPU each."""
    with loopback_cluster(run_dir, head_cpus=1, nodes=1) as (cluster, _):
        config = make_config(*SMOKE, "backend=ray", f"backend.address={cluster.address}")
        train(config, Path(run_dir))


if __name__ == "__main__":
    main(sys.argv[2])
