"""es.batch_rule=first_to_finish (es_atari/core/batches.py): the reference's batch rule, the
first whole pairs back. A full batch cuts the episodes still playing, on a pool and on a Ray
node pool (a loopback cluster in a namespace of its own, as tests/test_ray.py's); the batch's
pairs are logged, and a resume replays them bit for bit; the config is checked in one line."""

from __future__ import annotations

import json
import shutil
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pandas as pd
import pytest

from es_atari.core import batches, runlog
from es_atari.core.backends.pool import PoolBackend
from es_atari.core.loop import train

from .conftest import make_config, python_m, shas
from .test_ray import in_namespace, loopback_cluster, needs_cluster
from .test_ray_workers import Compiling, Converting, Episodes, Play

CARTPOLE = ("kind=classic", "budget=classic_smoke", "game=CartPole", "seed=0")
FIRST = (*CARTPOLE, "backend=pool", "backend.workers=2", "es.batch_rule=first_to_finish")
RUN = (*FIRST, "budget.generations=4", "checkpoint.every=2", "evaluate.at_end=false")


def test_pairs_are_written_as_ranges_and_read_back():
    for ids in ([], [0], [0, 1, 2, 5, 7, 8], [*range(2500), 2501]):
        text = batches.encode(ids)
        assert batches.decode(text).tolist() == ids
    assert batches.encode([0, 1, 2, 5, 7, 8]) == "0-2,5,7-8"


def test_a_torn_last_line_is_dropped_and_the_lines_past_the_checkpoint_are_the_plan(tmp_path):
    path = tmp_path / batches.BATCHES_FILE
    path.write_text('{"generation": 0, "pairs": "0-3"}\n{"generation": 1, "pairs": "0-2,4"}\n{"gen')
    log = batches.BatchLog(path)
    log.load(resumed_at=1)
    assert log.replay(0) is None and log.replay(1).tolist() == [0, 1, 2, 4]
    assert path.read_text().count("\n") == 2 and path.read_text().endswith("\n")
    log.append(1, log.replay(1))  # a replayed generation: its line is there already
    log.append(2, batches.decode("0-3"))
    assert pd.read_json(path, lines=True)["generation"].tolist() == [0, 1, 2]


def full_after(n: int) -> Callable[[int, object], bool]:
    """A map's `full`: the batch is full once n of its tasks have come back played."""
    played: list[int] = []

    def full(i: int, result: object) -> bool:
        played.extend([i] if result is not None else [])
        return len(played) >= n

    return full


def test_a_full_batch_cuts_the_episodes_still_playing_on_a_pool(tmp_path):
    pool = PoolBackend(Episodes, 2)
    started_long = tmp_path / "long"
    try:
        pids = {r[2] for r in pool.map([Play(0, 0.0)] * 4)}
        long = Play(1, 60.0, str(started_long))
        tasks = [Play(1, 0.05)] * 3 + [Play(1, 0.3)] + [long] * 2 + [Play(1, 0.05)] * 4
        full = full_after(4)
        started = time.monotonic()
        results = pool.map(tasks, full)
        took = time.monotonic() - started
        assert took < 10, took  # not the 60 s episodes'
        assert all(r is not None for r in results[:4]) and all(r is None for r in results[4:])
        assert started_long.read_text().count("\n") == 1  # one began (then cut), one never did
        # the same processes, no failure, and the next generation is played whole
        again = pool.map([Play(2, 0.05)] * 4)
        assert {r[2] for r in again} == pids and pool.failures() == 0
        assert pool.map([Play(1, 0.0)]) == [None]  # a closed generation's task: not played
    finally:
        pool.close()


def test_a_cut_waits_out_a_numba_compile_and_lands_after_it(tmp_path):
    """A cut raised inside numba's compiler would end its typing registries' generators for
    good, and every later compile in the worker would fail: it waits until the compiler lets
    go, then cuts."""
    pool = PoolBackend(Compiling, 2)
    marks = tmp_path / "marks"
    try:
        pool.map([Play(0, 0.0)] * 4)  # both workers up: the long task is the first dealt
        tasks = [Play(1, 60.0, str(marks))] + [Play(1, 0.05)] * 3
        started = time.monotonic()
        results = pool.map(tasks, full_after(2))
        took = time.monotonic() - started
        assert results[0] is None and took < 10, (results, took)  # cut, once released
        assert marks.read_text().split()[:2] == ["locked", "released"]  # not inside numba
        assert pool.failures() == 0 and pool.map([Play(2, 0.0)] * 2)[0] is not None
    finally:
        pool.close()


@pytest.mark.parametrize("mode", ["raise", "swallow"])
def test_a_cut_is_a_cut_whatever_the_code_it_lands_in_makes_of_it(mode):
    import functools

    pool = PoolBackend(functools.partial(Converting, mode), 2)
    try:
        tasks = [Play(1, 0.05)] * 2 + [Play(1, 60.0)] * 2
        started = time.monotonic()
        results = pool.map(tasks, full_after(2))
        assert time.monotonic() - started < 10
        assert results[2:] == [None, None] and pool.failures() == 0
    finally:
        pool.close()


@pytest.fixture(scope="module")
def first_run(tmp_path_factory) -> Path:
    return train(make_config(*RUN), tmp_path_factory.mktemp("first") / "run")


def _resume_from(run: Path, generation: int, to: Path, plan: dict[int, str] | None = None) -> Path:
    """`run` as a SIGKILL after its last row would leave it, with the checkpoints after
    `generation` gone, its plan's lines replaced by `plan`'s; then the same command again."""
    shutil.copytree(run, to)
    for f in (to / "checkpoints").glob("ckpt-*"):
        if int(f.stem.split("-")[1]) > generation:
            f.unlink()
    (to / runlog.FINAL_THETA_FILE).unlink()
    status = json.loads((to / "status.json").read_text()) | {"state": "running"}
    (to / "status.json").write_text(json.dumps(status))
    if plan:
        lines = [json.loads(x) for x in (to / batches.BATCHES_FILE).read_text().splitlines()]
        rows = [r | {"pairs": plan.get(r["generation"], r["pairs"])} for r in lines]
        (to / batches.BATCHES_FILE).write_text("".join(json.dumps(r) + "\n" for r in rows))
    return train(make_config(*RUN), to)


def _pairs(run: Path) -> list[str]:
    return pd.read_json(run / batches.BATCHES_FILE, lines=True)["pairs"].tolist()


def test_each_generations_pairs_are_logged_and_a_resume_replays_them_bit_for_bit(
    first_run, tmp_path
):
    pairs = _pairs(first_run)
    assert len(pairs) == 4  # a line per generation, each batch at least the population's pairs
    population = make_config(*RUN).es.population
    assert all(len(batches.decode(p)) >= population // 2 for p in pairs)
    for generation in (0, 2):  # from the first checkpoint, and from one mid-run
        resumed = _resume_from(first_run, generation, tmp_path / f"from{generation}")
        assert shas(resumed) == shas(first_run) and _pairs(resumed) == pairs


def test_the_logged_pairs_not_the_timing_make_a_replayed_batch(first_run, tmp_path):
    # generation 0, whose returns differ (later ones may all reach CartPole's cap, where every
    # batch of equal returns gives one update)
    plan = {0: "4-7", 1: "0,5-7"}  # the last pairs drawn: never the first back
    assert _pairs(first_run)[:2] != list(plan.values())
    resumed = _resume_from(first_run, 0, tmp_path / "planned", plan=plan)
    assert _pairs(resumed)[:2] == list(plan.values())
    progress = pd.read_csv(resumed / runlog.PROGRESS_FILE)
    assert progress["pop_return_std"].iloc[0] > 0 and shas(resumed)[0] != shas(first_run)[0]
    assert progress["cut_episodes"].iloc[:2].tolist() == [0, 0]  # a plain map of the plan


def test_a_mujoco_batch_meets_both_minimums_in_whole_pairs(tmp_path):
    overrides = ("env=mujoco", "policy=mlp", "es=mujoco", "budget=mujoco_smoke", "game=Hopper")
    config = make_config(
        *overrides, "seed=0", "backend=pool", "backend.workers=2", "evaluate.at_end=false"
    )
    config.es.batch_rule = "first_to_finish"
    run = train(config, tmp_path / "run")
    progress = pd.read_csv(run / runlog.PROGRESS_FILE)
    per_generation = progress["episodes"].diff().fillna(progress["episodes"])
    for text, episodes in zip(_pairs(run), per_generation, strict=True):
        assert 2 * len(batches.decode(text)) == episodes >= config.es.episodes_per_batch
    assert (progress["maps"] == 1).all()  # no waves


@pytest.mark.parametrize(
    "override, needle",
    [
        (
            "es.batch_rule=fastest",
            "es.batch_rule='fastest' is invalid; valid: members, first_to_finish",
        ),
        ("es.draw=0.5", "es.draw=0.5"),
    ],
)
def test_a_bad_batch_rule_or_draw_is_refused_in_one_line(tmp_path, override, needle):
    out = python_m("es_atari", *CARTPOLE, override, f"hydra.run.dir={tmp_path / 'run'}")
    assert out.returncode != 0 and needle in out.stderr, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1 and not (tmp_path / "run").exists()


@needs_cluster
@pytest.mark.slow
def test_a_full_batch_cuts_the_episodes_playing_on_every_node_pool(tmp_path):
    out = in_namespace("tests.test_first_to_finish", str(tmp_path / "run"), timeout=300)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    report = json.loads((tmp_path / "report.json").read_text())
    assert report["took_s"] < 20, report  # not the 60 s episodes'
    assert report["played"] >= 8 and report["long_played"] == 0, report
    assert report["long_started"] >= 1, report  # some were playing when the batch filled
    assert report["next_whole"] and report["failures"] == 0, report
    assert report["after_kill_played"] >= 30 and report["after_kill_failures"] == 1, report
    # a run through the loop on the node pools (its replicas' numba kernels loaded in their
    # first episodes, where a cut must wait: Cutter), each generation's pairs logged
    population = make_config(*CARTPOLE).es.population
    assert len(report["run_pairs"]) == 3 and min(report["run_pairs"]) >= population // 2, report
    assert report["run_shas"] == 3, report


def main(run_dir: str) -> None:
    """The Ray scenario: 2 nodes of 2 CPUs, a node pool of 2 replicas on each."""
    import os
    import signal
    import threading

    import ray

    from es_atari.core.backends import make_backend

    with loopback_cluster(run_dir, head_cpus=2, nodes=1, node_cpus=2) as (cluster, report):
        backend = make_backend(
            "ray", Episodes, None, address=cluster.address, replicas_per_actor=2, max_failures=3
        )
        try:
            backend.map([Play(0, 0.0)] * 8)
            marks = Path(run_dir).parent / "long"
            short, long = Play(1, 0.05), Play(1, 60.0, str(marks))
            tasks = [short] * 6 + [Play(1, 1.0)] * 2 + [long] * 4 + [short] * 20
            full = full_after(8)
            started = time.monotonic()
            results = backend.map(tasks, full)
            report["took_s"] = round(time.monotonic() - started, 2)
            report["played"] = sum(r is not None for r in results)
            report["long_played"] = sum(r is not None for r in results[8:12])
            report["long_started"] = marks.read_text().count("\n") if marks.exists() else 0
            report["next_whole"] = all(r is not None for r in backend.map([Play(2, 0.05)] * 8))
            report["failures"] = backend.failures()
            # an actor killed mid-map: what it held is dealt again, the batch still fills
            victim = backend._slots[-1]
            threading.Timer(0.5, os.kill, (ray.get(victim.where)[2], signal.SIGKILL)).start()
            results = backend.map([Play(3, 0.2)] * 60, full_after(30))
            report["after_kill_played"] = sum(r is not None for r in results)
            report["after_kill_failures"] = backend.failures()
        finally:
            backend.close()
        config = make_config(
            *CARTPOLE,
            "es.batch_rule=first_to_finish",
            "backend=ray",
            f"backend.address={cluster.address}",
            "backend.replicas_per_actor=2",
            "evaluate.at_end=false",
        )
        run = train(config, Path(run_dir) / "cartpole")
        report["run_pairs"] = [len(batches.decode(p)) for p in _pairs(run)]
        report["run_shas"] = len(set(shas(run)))


if __name__ == "__main__":
    main(*sys.argv[1:])
