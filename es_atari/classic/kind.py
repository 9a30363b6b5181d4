"""The classic-control kind (es_atari/core/kinds.py's `Kind`): what es_atari/core/loop.py calls
for env=classic. Light to import: gymnasium and the MLP load where a method needs them.

How it plugs into the core, as any kind does: its config schemas (config.py) and their yaml
options (conf/env/classic.yaml, policy/classic_mlp.yaml, es/classic.yaml, the budgets
classic_smoke and classic, and kind/classic.yaml that chooses them all), its replicas
(replica.py), the evaluate step (`play`) and the evaluation at the end (evaluation.py), and one
registration line in es_atari/kinds.py.

The evaluate step plays the generation's whole population (es.population episodes, antithetic
pairs in member order) and es.eval_episodes of the unperturbed theta in one map, so a batch is
fixed by the config alone. Its state is the observation statistics, merged from the rollouts
that recorded, in task order (es_atari/blocks/obstat.py: exact under any order), and broadcast
to every replica with the tell as the normalisation they give.
"""

from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING, Any, ClassVar

from es_atari.blocks.normalised import NormalisedObservations
from es_atari.classic.config import CLASSIC, SCHEMAS
from es_atari.classic.tasks import TASKS, ClassicTask, task
from es_atari.core import batches
from es_atari.core.backends import Backend
from es_atari.core.config import Config
from es_atari.core.generation import Ask, Generation
from es_atari.core.kinds import lazy
from es_atari.core.replica import EVAL_MEMBER

if TYPE_CHECKING:
    pass


def play(config: Config, backend: Backend, ask: Ask) -> Generation:
    """One generation's rollouts and the statistics after them (the module docstring)."""
    generation, indices, cap = ask.generation, ask.indices, ask.cap
    from es_atari.blocks.obstat import merge
    from es_atari.core.replica import RolloutTask

    members = 2 * len(indices)
    tasks = [RolloutTask(generation, m, int(indices[m // 2]), cap) for m in range(members)]
    evals = [
        RolloutTask(generation, EVAL_MEMBER, -1, cap, e) for e in range(config.es.eval_episodes)
    ]
    if config.es.batch_rule == "first_to_finish":  # the population's pairs, whichever
        whole = config.es.population // 2
        played = batches.play(backend, tasks, evals, lambda p, _: p >= whole, ask.replay)
        done, population = batches.generation_of(generation, played), played.population
    else:
        results = backend.map(tasks + evals)  # task order, whichever worker played each
        done, population = Generation.of(generation, results, members), results[:members]
    stat = merge(CLASSIC_KIND.statistics(config, ask.kind_state), (r.obstat for r in population))
    return replace(done, kind_state=stat.to_state())


class ClassicKind(NormalisedObservations):
    """gymnasium's classic control, the paper's MLP, observation normalisation."""

    name = CLASSIC
    schemas = SCHEMAS
    budgets = ("classic_smoke", "classic")  # conf/budget/ presets for this kind
    packages = ("gymnasium",)
    keys_added_later: ClassVar[dict[str, Any]] = {"es.batch_rule": "members", "es.draw": 2.0}
    play = staticmethod(play)

    tasks = TASKS
    find_task = staticmethod(task)

    validate = staticmethod(lazy("es_atari.classic.validation:validate"))

    policy = "es_atari.classic.env:policy_for"
    replica = "es_atari.classic.replica:ClassicReplica"

    @staticmethod
    def task_extras(config: Config, game: ClassicTask) -> dict[str, Any]:
        return {"discrete": game.actions is not None}

    evaluation = staticmethod(lazy("es_atari.classic.evaluation:evaluation_plan"))


CLASSIC_KIND = ClassicKind()
