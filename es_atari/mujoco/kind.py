"""The MuJoCo kind (es_atari/core/kinds.py's `Kind`): what es_atari/core/loop.py's
`run_generations` (Algorithm 2: ask, evaluate, tell, log) calls for env=mujoco, and what
surrounds it. Light to import: MuJoCo and the MLP load where a method needs them.

The evaluate step, `play`, is the reference's batch rule made deterministic. ES run_master
(openai/evolution-strategies-starter, es_distributed/es.py) ends a batch once both at least
`episodes_per_batch` training episodes and `timesteps_per_batch` training timesteps of the
generation have arrived, so there which episodes a batch holds depends on which workers answer
first. Here a batch is the shortest prefix of the generation's members (antithetic pairs in
member order: strategy.ask draws `es.population` / 2 noise indices) whose length is a multiple of
`es.wave_episodes` and which meets both minimums (all members, if none does). It is a function of
the config and the returns alone: the same on any number of workers, and after a resume.

The rule needs the episodes' lengths, which only playing them gives, but not a barrier every
`wave_episodes`: the first map deals every member the minimums are sure to need (the episode
minimum, and the timestep minimum at the longest episode the cap allows), and a map after it,
only when the members played so far fall short, deals what their mean length says the rest
needs. Members played beyond the batch are dropped (progress.csv `unused_episodes`); each map
is a barrier (`maps`). The generation's evaluation episodes (unperturbed theta, no
action noise) ride with the first map; as in the reference they count into the run's timesteps
but not into a batch's.

Observation statistics (Algorithm 2's only other shared state): each training result carries
its rollout's increments when that rollout recorded (probability `es.calc_obstat_prob`, drawn
from the rollout's seeded stream). The driver adds them to its statistics in task order (exact
sums: es_atari/blocks/obstat.py) and broadcasts the normalisation they give with `tell`: two float32
vectors, never parameters. The statistics are the driver's state and go into every
checkpoint's manifest (`driver.obstat`), so a resumed run normalises exactly as one never
stopped; at the end they are written beside theta_final.npy (obstat_final.json) for the
evaluation.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import TYPE_CHECKING, Any, ClassVar

from es_atari.blocks.normalised import NormalisedObservations
from es_atari.core import batches
from es_atari.core.backends import Backend
from es_atari.core.config import Config
from es_atari.core.generation import Ask, Generation
from es_atari.core.kinds import lazy
from es_atari.core.replica import EVAL_MEMBER
from es_atari.mujoco.config import MUJOCO as KIND_NAME
from es_atari.mujoco.config import SCHEMAS
from es_atari.mujoco.tasks import TASKS, ControlTask, task

if TYPE_CHECKING:
    from es_atari.mujoco.replica import MujocoResult


def batch_size(population: list[MujocoResult], config: Config) -> int | None:
    """The batch these members (a prefix, in member order) hold: the shortest prefix of whole
    `es.wave_episodes` that meets both of the reference's minimums; None: none meets them."""
    es, steps = config.es, 0
    for i, r in enumerate(population, start=1):
        steps += r.episode.steps
        whole = i % es.wave_episodes == 0
        if whole and i >= es.episodes_per_batch and steps >= es.timesteps_per_batch:
            return i
    return None


def members_to_deal(population: list[MujocoResult], cap: int, config: Config) -> int:
    """How many members the next map deals, in whole `es.wave_episodes`: the first, what the
    minimums need at the longest episodes `cap` allows; a later one, what they still need at the
    mean length played so far (an estimate: short, and another map follows; long, and the
    members past the batch are dropped)."""
    es, played = config.es, len(population)
    steps_left = es.timesteps_per_batch - sum(r.episode.steps for r in population)
    per_episode = (played and sum(r.episode.steps for r in population) / played) or cap
    need = max(es.episodes_per_batch - played, math.ceil(steps_left / per_episode), 1)
    return -(-need // es.wave_episodes) * es.wave_episodes


def play(config: Config, backend: Backend, ask: Ask) -> Generation:
    """One generation's rollouts, map by map until the batch is known (the module docstring)."""
    generation, indices, cap = ask.generation, ask.indices, ask.cap
    from es_atari.blocks.obstat import merge
    from es_atari.mujoco.replica import MujocoTask

    es = config.es
    evals = [MujocoTask(generation, EVAL_MEMBER, -1, cap, e) for e in range(es.eval_episodes)]
    if es.batch_rule == "first_to_finish":  # the reference's rule as it is: no waves
        return _first_to_finish(config, backend, ask, evals)
    played: list[MujocoResult] = []
    evaluation: list[MujocoResult] = []
    members, maps = 2 * len(indices), 0
    while (size := batch_size(played, config)) is None and len(played) < members:
        start = len(played)
        stop = min(start + members_to_deal(played, cap, config), members)
        tasks = [MujocoTask(generation, m, int(indices[m // 2]), cap) for m in range(start, stop)]
        results = backend.map(tasks + evals)  # task order, whichever worker played each
        played += results[: len(tasks)]
        evaluation += results[len(tasks) :]
        evals, maps = [], maps + 1
    population = played[: size or members]
    stat = merge(MUJOCO.statistics(config, ask.kind_state), (r.obstat for r in population))
    done = Generation.of(generation, [*population, *evaluation], len(population))
    unused = played[len(population) :]
    eval_steps = sum(r.episode.steps for r in evaluation)
    return replace(
        done,
        frames=done.frames + done.eval_frames,  # timesteps: every rollout (TimestepsSoFar)
        steps=done.steps + eval_steps,
        kind_state=stat.to_state(),
        busy_s=done.busy_s + sum(r.seconds for r in unused),  # the CPUs they took
        cpu_s=done.cpu_s + sum(r.cpu_seconds for r in unused),
        maps=maps,
        unused_episodes=len(unused),
    )


def _first_to_finish(config: Config, backend: Backend, ask: Ask, evals: list) -> Generation:
    """The first whole pairs back that meet both minimums (es_atari/core/batches.py), with
    the observation statistics of the batch's members, in member order."""
    from es_atari.blocks.obstat import merge
    from es_atari.mujoco.replica import MujocoTask

    es, g, cap = config.es, ask.generation, ask.cap
    tasks = [MujocoTask(g, m, int(ask.indices[m // 2]), cap) for m in range(2 * len(ask.indices))]

    def enough(pairs: int, steps: int) -> bool:
        return 2 * pairs >= es.episodes_per_batch and steps >= es.timesteps_per_batch

    played = batches.play(backend, tasks, evals, enough, ask.replay)
    stat = merge(MUJOCO.statistics(config, ask.kind_state), (r.obstat for r in played.population))
    done = batches.generation_of(g, played)
    eval_steps = sum(r.episode.steps for r in played.evaluation)
    return replace(
        done,
        frames=done.frames + done.eval_frames,  # timesteps: every rollout (TimestepsSoFar)
        steps=done.steps + eval_steps,
        kind_state=stat.to_state(),
    )


class MujocoKind(NormalisedObservations):
    """The MuJoCo side of es_atari/core/kinds.py's `Kind`: the paper's MLP on gymnasium's -v5
    tasks, the reference's batch rule in few maps, the observation statistics."""

    name = KIND_NAME
    schemas = SCHEMAS
    budgets = (
        "table1",
        "mujoco_smoke",
        "humanoid",
        "humanoid_walk",
        "humanoid_paper",
    )  # conf/budget/ presets for MuJoCo
    packages = ("mujoco", "gymnasium")
    keys_added_later: ClassVar[dict[str, Any]] = {
        "es.update": "openai",
        "es.top_directions": None,
        "es.reward_shift": 0.0,
        "es.batch_rule": "members",
        "es.draw": 2.0,
    }
    play = staticmethod(play)

    tasks = TASKS
    find_task = staticmethod(task)

    validate = staticmethod(lazy("es_atari.mujoco.validation:validate"))

    policy = "es_atari.mujoco.replica:make_policy"
    replica = "es_atari.mujoco.replica:MujocoReplica"

    @staticmethod
    def task_extras(config: Config, game: ControlTask) -> dict[str, Any]:
        return {"ac_bins": config.policy.ac_bins or game.ac_bins}

    evaluation = staticmethod(lazy("es_atari.mujoco.evaluation:evaluation_plan"))


MUJOCO = MujocoKind()
