"""experiments/scaling.py and its model (experiments/scaling_model.py) on tiny inputs: no Ray."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from experiments import scaling_cluster, scaling_report, scaling_workloads
from experiments.scaling_model import Costs, Layout, Rounds, Update, lpt_makespan

ROOT = Path(__file__).resolve().parents[1]


def test_with_zero_overheads_efficiency_is_the_ideal():
    episodes = np.full(40, 0.5)
    for design in ("before", "after"):
        row = scaling_cluster.simulate(design, Layout(8, 2, 4.0), Costs(), Update(), episodes)
        assert row["seconds_per_generation"] == pytest.approx(2.5)
        assert row["efficiency"] == pytest.approx(row["ideal_efficiency"]) == pytest.approx(1.0)
        assert row["overhead_frac"] == pytest.approx(0.0, abs=1e-9)


def test_per_task_overhead_makes_a_design_slower_and_chunks_help():
    episodes = np.random.default_rng(0).gamma(4.0, 0.01, size=400)
    costs = Costs(submit_s=2e-4, get_s=3e-4, wait_per_call_s=1e-6, latency_s=1e-4)
    layout = Layout(32, 2, 16.0)
    free = scaling_cluster.simulate("before", layout, Costs(), Update(), episodes)
    before = scaling_cluster.simulate("before", layout, costs, Update(), episodes)
    after = scaling_cluster.simulate("after", layout, costs, Update(), episodes)
    assert before["seconds_per_generation"] > free["seconds_per_generation"]
    assert before["efficiency"] < free["efficiency"] <= free["ideal_efficiency"] + 1e-9
    assert after["seconds_per_generation"] < before["seconds_per_generation"]


def test_the_update_split_across_a_machine_is_shorter_than_every_replica_doing_it():
    episodes = np.full(36, 0.1)
    update = Update(full_s=1.0, adam_s=0.01, contention=0.1)
    layout = Layout(18, 1, 18.0)
    before = scaling_cluster.simulate("before", layout, Costs(), update, episodes)
    after = scaling_cluster.simulate("after", layout, Costs(), update, episodes)
    assert before["update_s"] == pytest.approx(1.0 * (1 + 0.1 * 17))
    assert after["update_s"] == pytest.approx((1.0 / 18 + 0.01) * (1 + 0.1 * 17))
    assert after["seconds_per_generation"] < before["seconds_per_generation"]


def test_dealers_with_zero_costs_deal_as_the_ideal():
    episodes = np.full(64, 0.5)  # 64 equal episodes on 16 actors, 4 machines: 2.0 s
    row = scaling_cluster.simulate("after_dealers", Layout(16, 4, 4.0), Costs(), Update(), episodes)
    assert row["seconds_per_generation"] == pytest.approx(2.0)
    assert row["efficiency"] == pytest.approx(row["ideal_efficiency"]) == pytest.approx(1.0)
    after = scaling_cluster.simulate("after", Layout(16, 4, 4.0), Costs(), Update(), episodes)
    assert row["efficiency"] == pytest.approx(after["efficiency"])  # after's zero-cost dealing
    # a second level holds ranges a machine cannot give back: at most an episode more here
    two = scaling_cluster.simulate(
        "after_dealers", Layout(16, 4, 4.0), Costs(), Update(), episodes, group=2
    )
    assert 2.0 - 1e-9 <= two["seconds_per_generation"] <= 2.5 + 1e-9


def test_dealers_beat_one_driver_at_many_cpus_with_per_call_costs():
    episodes = np.random.default_rng(1).gamma(4.0, 0.01, size=1200)
    costs = Costs(submit_s=2e-4, get_s=4e-4, wait_per_call_s=1e-7, latency_s=1e-4)
    costs = Costs(**{**costs.__dict__, "ref_submit_s": 3e-4, "bcast_get_s": 3e-4})
    layout = Layout(360, 20, 18.0)
    one = scaling_cluster.simulate("after", layout, costs, Update(), episodes)
    dealers = scaling_cluster.simulate("after_dealers", layout, costs, Update(), episodes)
    assert dealers["seconds_per_generation"] < 0.5 * one["seconds_per_generation"]
    assert dealers["driver_cpu_s"] < one["driver_cpu_s"]
    assert dealers["efficiency"] <= dealers["ideal_efficiency"] + 1e-9


def test_the_ten_thousand_sweep_names_the_smallest_setting_that_meets_the_aim():
    from experiments import scaling_sweep

    ok = {"efficiency": 0.5, "ideal_efficiency": 0.5, "overhead_frac": 0.05}
    assert scaling_sweep.meets(ok)
    assert not scaling_sweep.meets(ok | {"overhead_frac": 0.2})
    assert not scaling_sweep.meets(ok | {"efficiency": 0.4})


def test_the_cost_sensitivity_scales_only_the_per_message_costs():
    from experiments import scaling_sweep

    episodes = np.random.default_rng(2).gamma(4.0, 0.01, size=600)
    works = {"atari_paper/Pong": {"episodes": [episodes]}, "humanoid": {"episodes": [episodes]}}
    costs = Costs(submit_s=2e-4, get_s=4e-4, wait_per_call_s=1e-7, latency_s=1e-4)
    costs = Costs(**{**costs.__dict__, "ref_submit_s": 3e-4, "actor_call_s": 5e-4})
    update = Update(0.01, 0.001, 0.0)
    rows = scaling_sweep.cost_sensitivity(
        works, dict.fromkeys(("atari_paper", "humanoid"), (costs, update)), cpus=72
    )
    assert len(rows) == 2 * len(scaling_sweep.SCALES) * 3
    layout = scaling_cluster.layout_for(72)
    measured = {  # at scale 1: the model with the measured costs, as the projections have it
        scaling_cluster.ONE_PER_ACTOR: scaling_cluster.simulate(
            "after", layout, costs, update, episodes
        ),
        "after": scaling_cluster.simulate("after", layout, costs, update, episodes, dealers=True),
        "after_dealers": scaling_cluster.simulate("after_dealers", layout, costs, update, episodes),
    }
    for r in rows:
        assert r["driver_call_s"] == pytest.approx(r["cost_scale"] * 6e-4)
        assert r["efficiency"] <= r["ideal_efficiency"] + 1e-9
        if r["cost_scale"] == 1.0:
            assert r["efficiency"] == measured[r["design"]]["efficiency"]
    # with every call free but the latency and the wait, the per-message costs are gone
    free = Costs(wait_per_call_s=1e-7, latency_s=1e-4)
    cheap = scaling_cluster.simulate("after", layout, free, update, episodes, dealers=True)[
        "efficiency"
    ]
    tenth = [r for r in rows if r["design"] == "after" and r["cost_scale"] == 0.1]
    assert abs(tenth[0]["efficiency"] - cheap) < abs(measured["after"]["efficiency"] - cheap)


def test_longer_humanoid_episodes_leave_the_same_overheads_a_smaller_share():
    from experiments import scaling_sweep

    falls = np.random.default_rng(4).gamma(
        4.0, 110 / 4 / scaling_workloads.HUMANOID_STEPS_PER_S, 2000
    )
    costs = Costs(submit_s=3e-4, get_s=3e-4, actor_call_s=5e-4, latency_s=1e-4)
    costs = Costs(**{**costs.__dict__, "pipe_send_s": 3e-5, "pipe_worker_s": 3e-5})
    update = Update(0.05, 0.002, 0.0)
    works = {"humanoid": {"episodes": [falls]}}
    rows = scaling_sweep.episode_lengths(works, {"humanoid": (costs, update)}, cpus=144)
    assert [r["episode_steps"] for r in rows] == [None, 250, 500, 1000]
    assert rows[0]["mean_episode_steps"] == pytest.approx(np.mean(falls) * 2950.0)
    assert all(r["episodes"] == 2000 for r in rows)
    ratios = [r["efficiency"] / r["ideal_efficiency"] for r in rows]
    assert ratios == sorted(ratios) and ratios[0] < ratios[-1]  # longer: the aim comes closer
    assert [r["overhead_frac"] for r in rows] == sorted(r["overhead_frac"] for r in rows)[::-1]
    # the update is the same whatever the length: only its share of a generation changes
    assert len({round(r["update_s"], 9) for r in rows}) == 1
    free = scaling_sweep.episode_lengths(works, {"humanoid": (Costs(), Update())}, cpus=144)
    # free messages and equal lengths: no node's share outlasts another's
    assert all(r["meets_aim"] and r["overhead_frac"] < 1e-9 for r in free[1:])


def test_a_pool_per_machine_deals_through_its_pipes_and_still_counts_the_update():
    from dataclasses import replace

    episodes = np.random.default_rng(3).gamma(4.0, 0.01, size=720)
    ray_costs = Costs(submit_s=3e-4, get_s=3e-4, actor_call_s=5e-4, latency_s=1e-4)
    ray_costs = replace(ray_costs, ref_submit_s=3e-4, bcast_get_s=3e-4)
    piped = replace(ray_costs, pipe_send_s=1e-5, pipe_recv_s=1e-5, pipe_worker_s=3e-5)
    layout, update = Layout(72, 4, 18.0), Update(0.1, 0.01, 0.0)
    by_ray = scaling_cluster.simulate("after", layout, ray_costs, update, episodes, dealers=True)
    by_pipes = scaling_cluster.simulate("after", layout, piped, update, episodes, dealers=True)
    assert by_pipes["seconds_per_generation"] < by_ray["seconds_per_generation"]
    assert by_pipes["update_s"] == by_ray["update_s"] > 0  # the pool's tell has the update
    assert by_pipes["efficiency"] <= by_pipes["ideal_efficiency"] + 1e-9
    # the pipes' costs are for the pools only: one replica per actor is the same either way
    one = scaling_cluster.simulate("after", layout, ray_costs, update, episodes)
    assert scaling_cluster.simulate("after", layout, piped, update, episodes) == one


def test_shared_cores_stretch_the_episodes():
    episodes = np.full(16, 0.1)  # 1.6 s of work on 2 cores, 8 actors
    row = scaling_cluster.simulate(
        "before", Layout(8, 1, 2.0, driver_shares=True), Costs(), Update(), episodes
    )
    assert row["seconds_per_generation"] == pytest.approx(0.8)


def test_the_model_is_deterministic_and_the_ideal_is_lpt():
    assert lpt_makespan([3, 3, 2, 2, 2], 2) == 7
    work = scaling_workloads.workloads(1)
    again = scaling_workloads.workloads(1)
    for name in work:
        assert np.array_equal(work[name]["episodes"][0], again[name]["episodes"][0])
    assert len(work["humanoid"]["episodes"][0]) == 10_030
    assert len(work["atari_paper/Pong"]["episodes"][0]) == 5_050


def test_report_rows_have_the_schema():
    cal = {
        "ray": {
            "actors": 8,
            "single": {"driver_s": 5e-4, "driver_main_s": 2e-4, "actor_s": 1e-4, "daemon_s": 0.0},
            "submit_main_s": 1e-4,
            "wait": {"per_call_s": 1e-7},
            "chunk_task_s": 1e-5,
            "idle_actor_cores": 0.0,
            "broadcast": {
                k: {
                    "by_value_per_actor_s": 5e-4,
                    "put_s": 1e-3,
                    "by_ref_per_actor_s": 4e-4,
                    "bytes": 6e4,
                }
                for k in ("atari_paper", "humanoid")
            },
        },
        "update": {
            k: {"gradient_1_s": 0.5, "adam_1_s": 0.01, "contention": 0.05}
            for k in ("atari_paper", "humanoid")
        },
    }
    out = scaling_report.report(cal, 1, [18], sweep=False)
    assert set(out["workloads"]) == {"atari_paper", "humanoid"}
    for rows in out["workloads"].values():
        designs = {"before", "after", "after_one_replica_per_actor", "after_dealers"}
        assert {r["design"] for r in rows} == designs
        for r in rows:
            for key in (
                "cpus",
                "design",
                "seconds_per_generation",
                "efficiency",
                "ideal_efficiency",
            ):
                assert key in r
            assert 0 < r["efficiency"] <= r["ideal_efficiency"] + 1e-9
    json.dumps(out)


@pytest.mark.parametrize(
    "args, needle",
    [
        (
            ["--json", "x.json", "--cpus", "18,lots"],
            "--cpus='18,lots' is invalid; valid: comma-separated",
        ),
        (["--json", "x.json", "--bogus"], "unrecognized arguments: --bogus; valid options:"),
        (
            ["--json", "x.json", "--from", "/nonexistent.json"],
            "--from='/nonexistent.json' is not a file",
        ),
    ],
)
def test_a_bad_argument_is_one_line(args, needle):
    out = subprocess.run(
        [sys.executable, "-m", "experiments.scaling", *args],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert out.returncode != 0
    assert needle in out.stderr
    assert len(out.stderr.strip().splitlines()) == 1, out.stderr
    assert "Traceback" not in out.stderr


def test_the_humanoid_projection_covers_the_committed_run(tmp_path, monkeypatch):
    from experiments import humanoid_projection

    monkeypatch.setattr(humanoid_projection, "CPUS", (18, 144))
    assert humanoid_projection.main(["--out", str(tmp_path)]) == 0
    data = json.loads((tmp_path / "humanoid_projection.json").read_text())
    # no schedule beats the work itself: the run's steps at the per-core rate, over 18 CPUs
    work_s = data["timesteps"] / humanoid_projection.HUMANOID_STEPS_PER_S
    assert data["projected_minutes_on_18_cpus"] * 60 >= work_s / 18
    assert set(data) >= {"text", "projected_minutes_on_18_cpus", "projected_minutes_on_144_cpus"}
    assert (tmp_path / "humanoid_projection.png").stat().st_size > 0


def test_the_pipes_are_measured_on_a_real_pool():
    from experiments.scaling_calibrate import measure_pipes
    from experiments.scaling_model import Costs

    pipes = measure_pipes(tasks=300, reps=1)
    assert set(pipes) == {"pipe_send_s", "pipe_recv_s", "pipe_worker_s"}
    assert 0 < pipes["pipe_send_s"] < 0.01 and pipes["pipe_worker_s"] >= 0
    Costs(**pipes)  # what model_costs passes on


def test_the_greedy_bound_deals_in_member_order_and_lpt_longest_first():
    from experiments.scaling_speedup import greedy_makespan

    assert greedy_makespan([1, 1, 2], 2) == 3  # the 2 comes last, onto a CPU that holds a 1
    assert lpt_makespan([1, 1, 2], 2) == 2
    assert greedy_makespan([0.5] * 40, 8) == pytest.approx(2.5) == lpt_makespan([0.5] * 40, 8)


def test_measured_lengths_follow_the_logged_quantiles():
    row = pd.Series(
        {"pop_length_min": 100.0, "pop_length_p10": 120.0, "pop_length_median": 5000.0}
        | {"pop_length_p90": 5000.0, "pop_length_max": 5000.0}
    )
    lengths = scaling_workloads.measured_lengths(row, 20_000, np.random.default_rng(0))
    assert lengths.min() >= 100 and lengths.max() == 5000
    assert np.mean(lengths < 120) == pytest.approx(0.1, abs=0.01)
    assert np.mean(lengths == 5000) == pytest.approx(0.5, abs=0.01)  # the cut half, at the cap


def test_speedup_rows_count_from_one_machine_and_carry_both_bounds():
    from experiments.scaling_speedup import speedup_rows

    episodes = [np.random.default_rng(1).gamma(4.0, 0.1, size=400)]
    plain = {"w": Rounds()}
    work = {"w": {"episodes": episodes, "population": 400}}
    rows = speedup_rows(work, {"w": (Costs(), Update())}, plain, (72,))
    designs = ("equal_shares", "on_demand", "first_to_finish")
    assert {(r["design"], r["slow_node"]) for r in rows} == {
        (d, s) for d in designs for s in (False, True)
    }
    for r in rows:
        assert 1 < r["speedup"] <= 72 * 1.001 and 1 < r["bound_greedy"] <= r["bound_lpt"] * 1.05
        assert 1 < r["free_first"] <= 72 * 1.001  # the rule with free messages
    # equal episodes: every machine's equal share ends together, so the slow one's ends last;
    # fed on demand, the slow machine takes fewer ranges
    equal = {"w": {"episodes": [np.full(400, 0.1)], "population": 400}}
    rows = speedup_rows(equal, {"w": (Costs(), Update())}, plain, (72,))
    seconds = {(r["design"], r["slow_node"]): r["seconds_per_generation"] for r in rows}
    assert seconds["equal_shares", True] > seconds["equal_shares", False]
    assert seconds["on_demand", True] >= seconds["on_demand", False]


@pytest.mark.parametrize("dealers", [False, True])
def test_the_loops_rounds_each_cost_their_round_trips_once(dealers):
    """With only latency L between machines (a node's pipes: next to free): the split is a
    round to every machine and back (2 L) more than the tell alone; a checkpoint is a call to
    the first replica (2 L and its save) and a round (2 L), spread over the generations it
    comes once in."""
    from experiments.scaling_dealers import DealerGeneration

    latency, save = 0.01, 0.3
    layout = Layout(8, 4, 2.0)
    episodes = np.full(32, 0.05)

    pipes = dict.fromkeys(("pipe_send_s", "pipe_recv_s", "pipe_worker_s"), 1e-12)

    def seconds(rounds: Rounds) -> float:
        costs = Costs(latency_s=latency, **pipes)
        if dealers:
            model = DealerGeneration(layout, costs, Update(), episodes, pipes=True, rounds=rounds)
        else:
            model = scaling_cluster.Generation(
                layout, costs, Update(), episodes, "after", True, rounds=rounds
            )
        return model.run()["seconds_per_generation"]

    tell = seconds(Rounds())
    assert seconds(Rounds(split=True)) == pytest.approx(tell + 2 * latency)
    every_1 = seconds(Rounds(split=True, checkpoint_every=1, save_s=save))
    assert every_1 == pytest.approx(tell + 2 * latency + 4 * latency + save)
    every_2 = seconds(Rounds(split=True, checkpoint_every=2, save_s=save))
    assert every_2 == pytest.approx(tell + 2 * latency + (4 * latency + save) / 2)


def test_the_drivers_own_machine_is_dealt_through_no_network():
    from experiments.scaling_dealers import DealerGeneration

    episodes = np.full(16, 0.05)

    pipes = dict.fromkeys(("pipe_send_s", "pipe_recv_s", "pipe_worker_s"), 1e-12)

    def seconds(local: bool) -> float:
        model = DealerGeneration(
            Layout(2, 1, 2.0),
            Costs(latency_s=0.01, **pipes),
            Update(),
            episodes,
            pipes=True,
            local_first=local,
        )
        return model.run()["seconds_per_generation"]

    assert seconds(True) == pytest.approx(16 * 0.05 / 2, abs=1e-9)  # the episodes alone
    assert seconds(False) > seconds(True) + 0.02  # a round trip at least


def test_first_to_finish_cuts_the_tail_that_on_demand_waits_for():
    """A generation whose few long episodes set on_demand's end: the first-to-finish batch
    ends before them, cutting what plays, and its bound (free messages) is no faster."""
    from experiments.scaling_dealers import DealerGeneration
    from experiments.scaling_first import FirstToFinishGeneration, first_bound

    rng = np.random.default_rng(3)
    episodes = np.where(rng.random(720) < 0.03, 3.0, 0.1)  # 3% thirty times longer
    layout, dealing = Layout(72, 4, 18.0), {"chunks": 2, "floor": 1.0, "pipes": True, "feed": 0.0}
    demand = DealerGeneration(layout, Costs(), Update(), episodes, **dealing).run()
    first = FirstToFinishGeneration(layout, Costs(), Update(), episodes, batch=720, **dealing)
    cut = first.run()
    assert cut["seconds_per_generation"] < 0.8 * demand["seconds_per_generation"]
    assert cut["aborted_cpu_s"] > 0  # episodes playing when the batch filled, their steps lost
    assert cut["seconds_per_generation"] >= first_bound(episodes, 72, 720) * 0.999
    # with the loop's rounds after it (the cut replicas' answers still in their pipes)
    rounds = Rounds(split=True, checkpoint_every=1, save_s=0.01)
    costs = Costs(latency_s=1e-4, pipe_send_s=3e-5, pipe_recv_s=3e-5, get_s=3e-4, submit_s=2e-4)
    both = FirstToFinishGeneration(
        layout, costs, Update(), episodes, batch=720, rounds=rounds, **dealing
    )
    timed = both.run()
    assert timed["tell_s"] > 0 and timed["checkpoint_s"] > 0
