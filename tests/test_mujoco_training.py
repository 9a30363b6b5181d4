"""MuJoCo through the training pipeline (Table 1): the config, the batch rule, observation
statistics under Algorithm 2, backends, resume, evaluation and the Table 1 report."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from omegaconf import OmegaConf

from es_atari.blocks.obstat import ObStat
from es_atari.core import checkpoint, runlog
from es_atari.core.config import ConfigError, to_config
from es_atari.core.generation import Ask
from es_atari.core.loop import train
from es_atari.core.validation import validate
from es_atari.mujoco import files as mujoco_files
from es_atari.mujoco.kind import MUJOCO as MUJOCO_KIND
from es_atari.mujoco.replica import EVAL_MEMBER, Episode, MujocoResult

from .conftest import made_once, make_config, python_m

MUJOCO = ("env=mujoco", "policy=mlp", "es=mujoco")
# A smoke run whose rollouts record observations half the time (the reference's 1% would leave
# the statistics at their prior in a run this short).
SMOKE = (*MUJOCO, "budget=mujoco_smoke", "game=Hopper", "seed=0", "es.calc_obstat_prob=0.5")


def _train(path: Path, *overrides: str) -> Path:
    return train(make_config(*SMOKE, *overrides), path)


def _shas(run_dir: Path) -> list[str]:
    return pd.read_csv(run_dir / runlog.PROGRESS_FILE)["theta_sha256"].tolist()


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, Path]:
    """Four runs of the same config, once for all of the session's workers."""

    def four(tmp: Path) -> None:
        _train(tmp / "serial", "backend=serial")
        _train(tmp / "pool2", "backend=pool", "backend.workers=2")
        # stopped after one generation (its checkpoint), then continued to the budget's three
        _train(tmp / "resumed", "backend=serial", "budget.generations=1")
        _train(tmp / "resumed", "backend=serial")
        # killed after logging its last generation, before that generation's checkpoint:
        # resumed from the checkpoint before, the generation is played again (on the pool)
        crashed = _train(tmp / "crashed", "backend=serial")
        for path in crashed.glob(f"{runlog.CHECKPOINT_DIR}/ckpt-000003.*"):
            path.unlink()
        for name in (runlog.FINAL_THETA_FILE, mujoco_files.OBSTAT_FILE, runlog.EVAL_FILE):
            (crashed / name).unlink()
        status = runlog.read_json(crashed / runlog.STATUS_FILE)
        runlog.write_json(crashed / runlog.STATUS_FILE, {**status, "state": "interrupted"})
        _train(crashed, "backend=pool", "backend.workers=2")

    tmp = made_once(tmp_path_factory, "mujoco-runs", four)
    return {name: tmp / name for name in ("serial", "pool2", "resumed", "crashed")}


# --- the config --------------------------------------------------------------------------------


def test_mujoco_config_composes_typed_and_validates():
    config = to_config(make_config(*MUJOCO, "budget=table1", "game=Hopper"))
    task = validate(config)
    assert (task.name, task.env_id, task.ac_bins) == ("Hopper", "Hopper-v5", "uniform:10")
    assert config.budget.frames == 31_600_000  # Table 3's ES timesteps at the 100% level
    assert type(config.es).__name__ == "MujocoESConfig" and config.env.kind == "mujoco"
    halfcheetah = to_config(make_config(*MUJOCO, "budget=table1", "game=HalfCheetah-v5"))
    assert halfcheetah.budget.frames == 4_320_000  # 1.5 x 2.88e6
    atari = to_config(make_config("budget=smoke"))
    assert type(atari.es).__name__ == "ESConfig" and not hasattr(atari.env, "kind")


@pytest.mark.parametrize(
    ("overrides", "needle"),
    [
        (("env=mujoco", "budget=smoke", "game=Hopper"), "policy=a3c_ff is invalid with env=mujoco"),
        (
            (*MUJOCO, "budget=mujoco_smoke"),
            "game='Pong' is atari's Pong, not a target of env=mujoco",
        ),
        (("policy=mlp", "budget=local"), "policy=mlp is invalid with env=atari"),
        ((*MUJOCO, "budget=mujoco_smoke", "game=Hopper", "es.wave_episodes=3"), "wave_episodes=3"),
        ((*MUJOCO, "budget=mujoco_smoke", "game=Hopper", "policy.ac_bins=x"), "policy.ac_bins"),
        (
            (*MUJOCO, "game=Hopper"),  # the default budget, local: Atari's population and cap
            "budget=local is invalid; valid: table1, mujoco_smoke, humanoid, humanoid_walk, "
            "humanoid_paper with env=mujoco",
        ),
    ],
)
def test_mixed_or_bad_mujoco_configs_are_refused_in_one_line(overrides, needle):
    with pytest.raises(ConfigError) as info:
        validate(to_config(make_config(*overrides)))
    assert needle in str(info.value) and "\n" not in str(info.value)


def test_a_budget_without_the_game_is_refused_in_one_line(tmp_path):
    out = python_m(
        "es_atari", *MUJOCO, "budget=table1", "game=Pong", f"hydra.run.dir={tmp_path / 'r'}"
    )
    assert out.returncode == 2 and "Traceback" not in out.stderr
    assert "game='Pong' has no budget.per_game entry; valid: HalfCheetah" in out.stderr
    assert not (tmp_path / "r").exists()


def test_the_table1_sweep_is_six_tasks_by_three_seeds():
    out = python_m("es_atari.sweep", "list", "+sweep=mujoco_table1")
    assert out.returncode == 0, out.stderr
    assert "18 jobs" in out.stdout
    assert "runs/sweeps/mujoco_table1/table1/Walker2d/seed=2" in out.stdout


# --- the batch rule and the statistics, with a stand-in backend -----------------------------------


class FakeBackend:
    """Plays nothing: episode lengths are a function of the member (`lengths`, or 10 + m);
    member m records a single observation [m, -m] when m % 3 == 0. Remembers every map call."""

    workers = 1

    def __init__(self, lengths=None) -> None:
        self.calls: list[list] = []
        self.lengths = lengths

    def map(self, tasks):
        self.calls.append(list(tasks))
        out = []
        for t in tasks:
            if t.member == EVAL_MEMBER:
                steps = 50
            else:
                steps = 10 + t.member if self.lengths is None else int(self.lengths[t.member])
            rec = t.member >= 0 and t.member % 3 == 0
            inc = (
                ObStat.from_observations(np.array([[t.member, -t.member]], float)) if rec else None
            )
            out.append(MujocoResult(t, Episode(float(t.member), steps, steps, False), 0.0, inc))
        return out


def test_batch_is_the_shortest_prefix_of_whole_waves_meeting_both_minimums_in_one_map():
    from es_atari.mujoco.kind import play

    config = to_config(
        make_config(
            *SMOKE,
            "es.wave_episodes=4",
            "es.episodes_per_batch=6",
            "es.timesteps_per_batch=100",
            "es.eval_episodes=2",
        )
    )
    backend = FakeBackend()
    prior = ObStat.zeros(2)
    done = play(config, backend, Ask(0, np.arange(200), 1000, {"obstat": prior.to_dict()}))
    # the minimums need 6 episodes, so one map of 8 (whole waves of 4) with the evaluation;
    # lengths 10..13 (46 steps), 14..17 (62): 108 >= 100 steps and 8 >= 6 episodes
    assert [len(c) for c in backend.calls] == [8 + 2]
    assert [t.member for t in backend.calls[0]][-3:] == [7, EVAL_MEMBER, EVAL_MEMBER]
    assert done.pairs == 4 and len(done.evaluation) == 2
    assert done.maps == 1 and done.unused_episodes == 0
    assert done.frames == done.steps == 108 + 2 * 50  # every rollout's timesteps
    assert done.eval_frames == 100
    recorded = np.array([[m, -m] for m in range(8) if m % 3 == 0], float)
    assert ObStat.from_dict(done.kind_state["obstat"]) == ObStat.from_observations(recorded)
    norm = MUJOCO_KIND.broadcast(config, done.kind_state)  # what every replica's tell receives
    np.testing.assert_array_equal(norm.mean, ObStat.from_observations(recorded).mean())


def test_batch_stops_at_the_population_cap():
    from es_atari.mujoco.kind import play

    config = to_config(make_config(*SMOKE, "es.wave_episodes=4", "es.timesteps_per_batch=10000"))
    backend = FakeBackend()
    kind_state = {"obstat": ObStat.zeros(2).to_dict()}
    done = play(config, backend, Ask(0, np.arange(3), 1000, kind_state))  # 3 pairs drawn
    assert done.pairs == 3 and [len(c) for c in backend.calls] == [6 + 1]


def _batch_in_waves(lengths, wave, episodes, timesteps):
    """The batch rule as it was dealt before: wave after wave of `wave` members until both
    minimums are met after a wave, or no member is left."""
    batch = 0
    while batch < len(lengths):
        batch = min(batch + wave, len(lengths))
        if batch >= episodes and sum(lengths[:batch]) >= timesteps:
            break
    return batch


@pytest.mark.parametrize("seed", range(6))
def test_few_maps_give_the_batch_that_waves_gave_and_drop_only_what_lies_beyond(seed):
    from es_atari.mujoco.kind import play

    rng = np.random.default_rng(seed)
    wave, episodes = int(rng.choice([2, 4, 20])), int(rng.integers(2, 60))
    timesteps = int(rng.integers(100, 20000))
    lengths = rng.integers(5, 400, size=400) * (rng.random(400) < 0.9) + 1  # some of 1 step
    config = to_config(
        make_config(
            *SMOKE,
            f"es.wave_episodes={wave}",
            f"es.episodes_per_batch={episodes}",
            f"es.timesteps_per_batch={timesteps}",
            "es.eval_episodes=1",
        )
    )
    backend = FakeBackend(lengths)
    done = play(
        config, backend, Ask(0, np.arange(200), 1000, {"obstat": ObStat.zeros(2).to_dict()})
    )
    expected = _batch_in_waves(lengths, wave, episodes, timesteps)
    assert len(done.population) == expected
    assert [r.task.member for r in done.population] == list(range(expected))
    played = sum(len(c) for c in backend.calls) - 1  # less the evaluation
    assert done.unused_episodes == played - expected >= 0
    assert done.maps == len(backend.calls) <= 4  # the waves' barriers: up to 200 here
    assert done.frames == sum(lengths[:expected]) + 50  # the batch's and the evaluation's


# --- end to end --------------------------------------------------------------------------------


@pytest.mark.slow
def test_serial_and_pool_give_the_same_theta_and_statistics(runs):
    shas = {name: _shas(d) for name, d in runs.items()}
    assert len(shas["serial"]) == 3 and len(set(shas["serial"])) == 3
    assert shas["serial"] == shas["pool2"]
    final = {name: runlog.read_json(d / mujoco_files.OBSTAT_FILE) for name, d in runs.items()}
    assert final["serial"] == final["pool2"]  # merged from 2 replicas' increments == 1 process's
    assert final["serial"]["count"] > 100  # observations were recorded
    thetas = [np.load(d / runlog.FINAL_THETA_FILE) for d in runs.values()]
    assert all(np.array_equal(thetas[0], t) for t in thetas[1:])


@pytest.mark.slow
def test_resume_is_bit_identical(runs):
    assert _shas(runs["resumed"]) == _shas(runs["serial"]) == _shas(runs["crashed"])
    resumed = runlog.read_json(runs["crashed"] / runlog.STATUS_FILE)["resumed"]
    assert resumed == 1 and len(list((runs["crashed"] / ".hydra").glob("resumed-*"))) == 1
    a = pd.read_csv(runs["serial"] / runlog.PROGRESS_FILE)
    b = pd.read_csv(runs["resumed"] / runlog.PROGRESS_FILE)
    cols = ["generation", "frames", "steps", "episodes", "eval_frames", "pop_return_mean"]
    pd.testing.assert_frame_equal(a[cols], b[cols])
    final = [runlog.read_json(runs[n] / mujoco_files.OBSTAT_FILE) for n in ("serial", "resumed")]
    assert final[0] == final[1] == runlog.read_json(runs["crashed"] / mujoco_files.OBSTAT_FILE)
    manifest = checkpoint.latest_valid(runs["resumed"])
    stats = manifest["driver"]["kind_state"]["obstat"]  # the kind's state, opaque to the core
    assert ObStat.from_dict(stats) == ObStat.from_dict(final[0]["exact"])


@pytest.mark.slow
def test_progress_counts_timesteps_of_every_rollout(runs):
    d = runs["pool2"]
    df = pd.read_csv(d / runlog.PROGRESS_FILE)
    assert list(df.columns) == list(runlog.PROGRESS_COLUMNS)
    assert (df["frames"] == df["steps"]).all()  # MuJoCo: a frame is a timestep
    per_gen = df["steps"].diff().fillna(df["steps"].iloc[0])
    # a batch: whole waves of 10 episodes until >= 1000 training timesteps, plus 1 evaluation
    episodes = df["episodes"].diff().fillna(df["episodes"].iloc[0])
    assert (per_gen >= 1000).all() and (episodes % 10 == 0).all()
    assert (df["eval_frames"] <= df["frames"]).all() and df["eval_episodes"].eq(1).all()
    meta = runlog.read_json(d / runlog.RUN_FILE)
    assert meta["env_id"] == "Hopper-v5" and meta["n_params"] == 6878 and meta["ob_dim"] == 11
    status = runlog.read_json(d / runlog.STATUS_FILE)
    assert status["state"] == "finished" and status["frames"] == df["frames"].iloc[-1]


@pytest.mark.slow
def test_evaluation_of_a_mujoco_run(runs):
    from es_atari.core.evaluation import evaluate_run

    d = runs["serial"]
    report = evaluate_run(d, ["evaluate.episodes=3", "evaluate.workers=2"])
    saved = runlog.read_json(d / runlog.EVAL_FILE)
    assert saved["scores"] == report["scores"] and len(saved["scores"]) == 3
    assert saved["game"] == "Hopper" and not saved["protocol"]["table2"]
    assert saved["frames"] == sum(saved["episode_steps"])
    assert saved["theta_sha256"] == _shas(d)[-1]
    again = evaluate_run(d, ["evaluate.episodes=3"])  # noise-free and seeded: the same episodes
    assert again["scores"] == report["scores"]
    assert list((d / runlog.EVAL_ARCHIVE_DIR).glob("eval-*.json"))


# --- Table 1 in the report, from hand-made run directories -------------------------------------


def _fake_mujoco_run(root: Path, task: str, seed: int, curve: list[tuple[int, float]]) -> Path:
    d = root / task / f"seed={seed}"
    cfg = make_config(*MUJOCO, "budget=table1", f"game={task}", f"seed={seed}")
    runlog.write_text(d / ".hydra" / "config.yaml", OmegaConf.to_yaml(cfg, resolve=True))
    progress = runlog.ProgressLog(d / runlog.PROGRESS_FILE)
    for g, (steps, score) in enumerate(curve):
        row = dict.fromkeys(runlog.PROGRESS_COLUMNS, 0)
        row.update(generation=g, frames=steps, steps=steps, eval_return_mean=score)
        progress.append(row)
    state = {"state": "finished", "frames": curve[-1][0], "updated": time.time()}
    runlog.write_json(d / runlog.STATUS_FILE, state)
    return d


def test_table1_from_hand_made_run_directories(tmp_path):
    from analysis.report import write_report
    from analysis.runs import load_runs

    root = tmp_path / "runs"
    # HalfCheetah, two seeds whose mean crosses TRPO's 25% level (-1.35) at 2e5 and its 50%
    # level (793.55) at 4e5, and never 75%; Hopper, one seed that reaches nothing.
    _fake_mujoco_run(root, "HalfCheetah", 0, [(100_000, -50.0), (200_000, 0.0), (400_000, 900)])
    _fake_mujoco_run(root, "HalfCheetah", 1, [(100_000, -30.0), (200_000, 10.0), (400_000, 700)])
    _fake_mujoco_run(root, "Hopper", 0, [(100_000, 10.0), (300_000, 20.0)])
    page = write_report(load_runs([root]), tmp_path / "report", "test", reps=100)
    text = page.read_text()
    assert "## Table 1: MuJoCo" in text and "Seeds per task: HalfCheetah 2, Hopper 1." in text
    table = pd.read_csv(tmp_path / "report" / "table1_table1.csv")
    hc = table[table["environment"] == "HalfCheetah"].set_index("pct_trpo_progress")
    assert hc.loc[25, "ours_timesteps"] == 200_000 and hc.loc[50, "ours_timesteps"] == 400_000
    assert hc.loc[25, "ours_over_trpo"] == pytest.approx(200_000 / 9.05e5)
    assert hc.loc[25, "ours_over_es_paper"] == pytest.approx(200_000 / 1.36e5)
    assert np.isnan(hc.loc[75, "ours_timesteps"])
    assert "not reached in 4e+05 timesteps" in text and "not reached in 3e+05 timesteps" in text
    assert (
        "| HalfCheetah | 25% | -1.35 | 9.05e+05 | 1.36e+05 | 0.15 | 2e+05 | 0.22 | 1.47 |" in text
    )
    assert "Hopper: no healthy reward on the terminating step" in text
    assert "gymnasium's -v5 tasks" in text  # analysis/table1.py's version note
    assert (tmp_path / "report" / "figures" / "table1_table1.png").stat().st_size > 10_000
    assert "figures/table1_table1.png" in text


# --- Humanoid, and a video of a MuJoCo run -----------------------------------------------------

HUMANOID = (*MUJOCO, "budget=mujoco_smoke", "game=Humanoid", "seed=0", "policy.hidden=[256,256]")


def test_a_humanoid_smoke_run_is_the_same_on_serial_and_pool(tmp_path):
    # half the rollouts record observations, so that the merge has many increments to add
    humanoid = (*HUMANOID, "es.calc_obstat_prob=0.5", "evaluate.at_end=false")
    serial = train(make_config(*humanoid, "backend=serial"), tmp_path / "serial")
    pool = train(make_config(*humanoid, "backend=pool", "backend.workers=2"), tmp_path / "pool")
    assert len(set(_shas(serial))) == 3 and _shas(serial) == _shas(pool)
    stats = [runlog.read_json(d / mujoco_files.OBSTAT_FILE) for d in (serial, pool)]
    assert stats[0] == stats[1]  # the 2 replicas' increments, merged, are the 1 process's
    assert len(stats[0]["mean"]) == 348 and stats[0]["count"] > 100  # -v5's observation
    run = runlog.read_json(serial / runlog.RUN_FILE)
    assert (run["env_id"], run["ob_dim"], run["ac_dim"]) == ("Humanoid-v5", 348, 17)
    assert run["n_params"] == (348 * 256 + 256) + (256 * 256 + 256) + (256 * 17 + 17)


def test_a_video_of_a_mujoco_run_plays_in_a_browser_and_changes_no_score(runs, tmp_path):
    av = pytest.importorskip("av")
    from es_atari.core.evaluation import EvaluationError, evaluate_run
    from es_atari.mujoco.evaluation import check_offscreen_gl

    try:  # a machine without Debian's headless OpenGL (.ci/run installs it)
        check_offscreen_gl()
    except EvaluationError as e:
        pytest.skip(str(e))

    d = runs["serial"]
    plain = evaluate_run(d, ["evaluate.episodes=2", f"evaluate.out={tmp_path / 'plain'}"])
    watched = evaluate_run(
        d,
        [
            "evaluate.episodes=2",
            "evaluate.video=true",
            "evaluate.video_max_steps=30",
            f"evaluate.out={tmp_path / 'video'}",
        ],
    )
    assert watched["scores"] == plain["scores"]  # rendering reads the simulation, never moves it
    assert watched["video"] == ["eval_episode0.mp4"]  # 480 px renders: no GIF
    with av.open(str(tmp_path / "video" / "eval_episode0.mp4")) as container:
        stream = container.streams.video[0]
        frames = sum(1 for _ in container.decode(stream))
        codec, pix_fmt = stream.codec_context.name, stream.codec_context.pix_fmt
    assert (codec, pix_fmt) == ("h264", "yuv420p")
    assert frames == min(30, watched["episode_steps"][0])
