"""The reference's batch rule, `es.batch_rule=first_to_finish`, and the log that replays it.

ES run_master (openai/evolution-strategies-starter, es_distributed/es.py) pops results as they
arrive, whichever worker sent them, until the batch's minimums are met; results for an older
theta are dropped. So no worker waits for another's last episode, and which members make a
batch depends on timing. Here (`play`): the members of `es.draw` times the population are
dealt in member order, evaluation episodes first; the backend is told, after each result,
whether the batch is full (`Backend.map`'s `full`): every evaluation episode back and the
kind's minimums met by whole antithetic pairs. Once it is, the backend deals nothing more and
cuts the episodes still playing (es_atari/core/backends/pool_process.py): their steps are lost,
counted in progress.csv's `cut_episodes`. The batch is every pair both of whose members came back,
in pair order; a member whose pair did not is dropped (`unused_episodes`).

Because the batch is a function of timing, not of the config, each generation's pairs go to
the run directory's `batches.jsonl` (`BatchLog`) before its update is logged, and a resumed run
replays the generations it redoes from there: the same pairs, played as a plain map, give the
same returns and so the same theta, bit for bit. Past the log, the rule is timing's again: two
runs of the same config need not agree, on any number of workers (the `members` rule does).

batches.jsonl, one JSON object a line (pandas.read_json(path, lines=True)):
    generation  the generation
    pairs       its batch's antithetic pairs, as ranges "a-b,c,d-e" (inclusive, sorted)
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from es_atari.core.backends import Backend
from es_atari.core.generation import Generation

BATCH_RULES = ("members", "first_to_finish")
BATCHES_FILE = "batches.jsonl"

Enough = Callable[[int, int], bool]  # (whole pairs back, their steps) -> the batch is full


@dataclass(frozen=True)
class Played:
    """A first_to_finish generation's results: its batch, what it played beside it."""

    pair_ids: np.ndarray  # the batch's pairs, sorted
    population: list[Any]  # their members' results, member order (2 a pair: +, -)
    evaluation: list[Any]
    unused: list[Any]  # members back whose pair was not
    cut: int  # members dealt, then cut short or never played


def play(
    backend: Backend,
    members: Sequence[Any],
    evals: Sequence[Any],
    enough: Enough,
    replay: np.ndarray | None = None,
) -> Played:
    """`members` (2 a pair, member order) and `evals` played first-to-finish; with `replay`,
    exactly those pairs, in one map that waits for all."""
    if replay is not None:
        chosen = [m for p in replay for m in (2 * int(p), 2 * int(p) + 1)]
        results = backend.map([*evals, *(members[m] for m in chosen)])
        ev, pop = results[: len(evals)], results[len(evals) :]
        return Played(np.asarray(replay, dtype=np.int64), pop, ev, [], 0)
    back: dict[int, Any] = {}
    state = {"evals": 0, "pairs": 0, "steps": 0}

    def full(i: int, result: Any) -> bool:
        if result is not None:
            if i < len(evals):
                state["evals"] += 1
            else:
                m = i - len(evals)
                back[m] = result
                other = back.get(m ^ 1)
                if other is not None:
                    state["pairs"] += 1
                    state["steps"] += result.episode.steps + other.episode.steps
        return state["evals"] == len(evals) and enough(state["pairs"], state["steps"])

    results = backend.map([*evals, *members], full)
    ev, pop = results[: len(evals)], results[len(evals) :]
    if any(r is None for r in ev):
        raise RuntimeError("an evaluation episode of the generation did not come back")
    whole = [
        p for p in range(len(pop) // 2) if pop[2 * p] is not None and pop[2 * p + 1] is not None
    ]
    pair_ids = np.asarray(whole, dtype=np.int64)
    if not enough(
        len(whole), sum(pop[2 * p].episode.steps + pop[2 * p + 1].episode.steps for p in whole)
    ):
        raise RuntimeError(
            f"the batch is short: {len(whole)} whole pairs of {len(pop) // 2} members' pairs "
            "came back (es.draw too small for the batch's minimums?)"
        )
    in_batch = {m for p in whole for m in (2 * p, 2 * p + 1)}
    population = [pop[m] for p in whole for m in (2 * p, 2 * p + 1)]
    unused = [r for m, r in enumerate(pop) if r is not None and m not in in_batch]
    cut = sum(r is None for r in pop)
    return Played(pair_ids, population, ev, unused, cut)


def generation_of(generation: int, played: Played) -> Generation:
    """The loop's view of a first_to_finish generation: its batch, the members it dropped
    (their CPU time counted, as the members rule's unused ones) and those it cut."""
    pop, unused = played.population, played.unused
    done = Generation.of(generation, [*pop, *played.evaluation], len(pop))
    return replace(
        done,
        busy_s=done.busy_s + sum(r.seconds for r in unused),
        cpu_s=done.cpu_s + sum(r.cpu_seconds for r in unused),
        unused_episodes=len(unused),
        pair_ids=played.pair_ids,
        cut_episodes=played.cut,
    )


def encode(pairs: np.ndarray) -> str:
    """Sorted pair ids as inclusive ranges: [0, 1, 2, 5, 7, 8] -> "0-2,5,7-8"."""
    out, ids = [], [int(p) for p in pairs]
    i = 0
    while i < len(ids):
        j = i
        while j + 1 < len(ids) and ids[j + 1] == ids[j] + 1:
            j += 1
        out.append(str(ids[i]) if i == j else f"{ids[i]}-{ids[j]}")
        i = j + 1
    return ",".join(out)


def decode(text: str) -> np.ndarray:
    ids: list[int] = []
    for part in filter(None, text.split(",")):
        lo, _, hi = part.partition("-")
        ids.extend(range(int(lo), int(hi or lo) + 1))
    return np.asarray(ids, dtype=np.int64)


class BatchLog:
    """The run's batches.jsonl: appended a line per generation, fsynced; on a resume the lines
    of the generations it redoes are its plan (`replay`), and stay, as they will be redone."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.plan: dict[int, np.ndarray] = {}
        self.logged: set[int] = set()

    def load(self, resumed_at: int) -> None:
        """Read what a run before this one logged; a torn last line (a kill mid-write) is
        dropped, and the file rewritten without it."""
        if not self.path.exists():
            return
        lines = self.path.read_text().splitlines(keepends=True)
        kept = []
        for line in lines:
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                break
            if not line.endswith("\n"):
                break
            kept.append(line)
            self.logged.add(int(row["generation"]))
            if int(row["generation"]) >= resumed_at:
                self.plan[int(row["generation"])] = decode(row["pairs"])
        if len(kept) != len(lines):
            tmp = self.path.with_suffix(".tmp")
            tmp.write_text("".join(kept))
            os.replace(tmp, self.path)

    def replay(self, generation: int) -> np.ndarray | None:
        return self.plan.get(generation)

    def append(self, generation: int, pairs: np.ndarray) -> None:
        if generation in self.logged:  # a replayed generation: its line is there already
            return
        line = json.dumps({"generation": generation, "pairs": encode(pairs)}) + "\n"
        with open(self.path, "a") as f:
            f.write(line)
            f.flush()
            os.fsync(f.fileno())
        self.logged.add(generation)
