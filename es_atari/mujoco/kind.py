"""The MuJoCo kind (es_atari/core/kinds.py's `Kind`): what es_atari/core/loop.py's
`run_generations` (Algorithm 2: ask, evaluate, tell, log) calls for env=mujoco, and what
surrounds it. Light to import: MuJoCo and the MLP load where a method needs them.

The evaluate step, `play`, is the reference's batch rule made deterministic. ES run_master
(openai/evolution-strategies-starter, es_distributed/es.py) ends a batch once both at least
`episodes_per_batch` training episodes and `timesteps_per_batch` training timesteps of the
generation have arrived, so there which episodes a batch holds depends on which workers answer
first. Here the generation's antithetic pairs (strategy.ask draws `es.population` / 2 noise
indices; a batch uses the first k) are dealt in waves of `es.wave_episodes`, in member order, and
another wave starts only while a minimum is unmet after the waves before it. A batch is then a
function of the config and the returns alone: the same on any number of workers, and after a
resume. The generation's evaluation episodes (unperturbed theta, no action noise) ride with the
first wave; as in the reference they count into the run's timesteps but not into a batch's.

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

from dataclasses import replace
from typing import TYPE_CHECKING, Any, ClassVar

from es_atari.blocks.normalised import NormalisedObservations
from es_atari.core.backends import Backend
from es_atari.core.config import Config
from es_atari.core.generation import Ask, Generation
from es_atari.core.kinds import lazy
from es_atari.core.replica import EVAL_MEMBER
from es_atari.mujoco.config import MUJOCO as KIND_NAME
from es_atari.mujoco.config import SCHEMAS
from es_atari.mujoco.files import OBSTAT_FILE
from es_atari.mujoco.tasks import TASKS, ControlTask, task

if TYPE_CHECKING:
    from es_atari.mujoco.replica import MujocoResult


def batch_full(population: list[MujocoResult], config: Config) -> bool:
    """Both of the reference's minimums met by these training results."""
    es = config.es
    timesteps = sum(r.episode.steps for r in population)
    return len(population) >= es.episodes_per_batch and timesteps >= es.timesteps_per_batch


def play(config: Config, backend: Backend, ask: Ask) -> Generation:
    """One generation's rollouts, wave by wave until the batch is full (the module docstring)."""
    generation, indices, cap = ask.generation, ask.indices, ask.cap
    from es_atari.blocks.obstat import merge
    from es_atari.mujoco.replica import MujocoTask

    es = config.es
    evals = [MujocoTask(generation, EVAL_MEMBER, -1, cap, e) for e in range(es.eval_episodes)]
    population: list[MujocoResult] = []
    evaluation: list[MujocoResult] = []
    members = 2 * len(indices)
    while len(population) < members and not batch_full(population, config):
        start = len(population)
        wave = [
            MujocoTask(generation, m, int(indices[m // 2]), cap)
            for m in range(start, min(start + es.wave_episodes, members))
        ]
        results = backend.map(wave + evals)  # task order, whichever worker played each
        population += results[: len(wave)]
        evaluation += results[len(wave) :]
        evals = []
    stat = merge(MUJOCO.statistics(config, ask.kind_state), (r.obstat for r in population))
    done = Generation.of(generation, [*population, *evaluation], len(population))
    eval_steps = sum(r.episode.steps for r in evaluation)
    return replace(
        done,
        frames=done.frames + done.eval_frames,  # timesteps: every rollout (TimestepsSoFar)
        steps=done.steps + eval_steps,
        kind_state=stat.to_state(),
    )


class MujocoKind(NormalisedObservations):
    """The MuJoCo side of es_atari/core/kinds.py's `Kind`: the paper's MLP on gymnasium's -v5
    tasks, the batch in fixed waves, the observation statistics."""

    name = KIND_NAME
    schemas = SCHEMAS
    budgets = (
        "table1",
        "mujoco_smoke",
        "humanoid",
        "humanoid_walk",
        "humanoid_paper",
    )  # es_atari/conf/budget/ presets for MuJoCo
    unit = "timesteps"
    packages = ("mujoco", "gymnasium")
    policy_files = (OBSTAT_FILE,)
    keys_added_later: ClassVar[dict[str, Any]] = {
        "es.update": "openai",
        "es.top_directions": None,
        "es.reward_shift": 0.0,
    }
    play = staticmethod(play)

    tasks = TASKS
    find_task = staticmethod(task)

    validate = staticmethod(lazy("es_atari.mujoco.validation:validate"))

    @staticmethod
    def num_params(config: Config, game: ControlTask) -> int:
        from es_atari.mujoco.replica import make_policy

        return make_policy(config, game).num_params

    replica = "es_atari.mujoco.replica:MujocoReplica"

    @staticmethod
    def task_extras(config: Config, game: ControlTask) -> dict[str, Any]:
        return {"ac_bins": config.policy.ac_bins or game.ac_bins}

    evaluation = staticmethod(lazy("es_atari.mujoco.evaluation:evaluation_plan"))


MUJOCO = MujocoKind()
