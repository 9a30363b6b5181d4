"""Game names as the paper writes them, mapped to ALE ids (data/games.csv).

The table is the same as analysis/reference/games.csv, whose provenance
analysis/reference/README.md gives (every id checked with gymnasium 1.4.0 and ale-py 0.12.1).
A game may be given by its paper name ("Q*Bert", "Montezuma's Revenge"), by its ALE id
("ALE/Qbert-v5"), by the v4 id ("QbertNoFrameskip-v4"), or by the ROM name ("qbert"); matching
ignores case, spaces and punctuation.
"""

from __future__ import annotations

import csv
import difflib
import re
from dataclasses import dataclass
from functools import cache
from importlib.resources import files


class UnknownGameError(ValueError):
    """A game name that matches nothing; the message lists the closest names."""


@dataclass(frozen=True)
class Game:
    name: str  # as the paper's Table 2 writes it
    ale_id: str  # gymnasium id, e.g. ALE/Pong-v5
    rom: str  # ale-py ROM name, e.g. pong
    n_actions: int  # size of the minimal action set

    @property
    def slug(self) -> str:
        """A file-system-safe name: ALE's CamelCase id stem, e.g. 'Qbert', 'MontezumaRevenge'."""
        return self.ale_id.removeprefix("ALE/").removesuffix("-v5")


def _key(name: str) -> str:
    return re.sub(r"[^a-z0-9]", "", name.lower())


@cache
def all_games() -> tuple[Game, ...]:
    """The 50 games of the paper's Table 2, in the table's order."""
    with files("es_atari.atari").joinpath("data/games.csv").open() as f:
        return tuple(
            Game(row["game"], row["ale_id"], row["rom"], int(row["n_actions_minimal"]))
            for row in csv.DictReader(f)
        )


@cache
def _aliases() -> dict[str, Game]:
    table: dict[str, Game] = {}
    for game in all_games():
        stem = game.slug
        for alias in (game.name, game.ale_id, stem, f"{stem}NoFrameskip-v4", game.rom):
            table[_key(alias)] = game
    return table


def resolve_game(name: str) -> Game:
    """The game called `name`, or UnknownGameError naming the closest matches."""
    game = _aliases().get(_key(str(name)))
    if game is not None:
        return game
    names = [g.name for g in all_games()]
    close = difflib.get_close_matches(str(name), names, n=3, cutoff=0.4)
    close += [n for n in names if _key(str(name)) and _key(str(name)) in _key(n) and n not in close]
    hint = f"did you mean {', '.join(repr(c) for c in close[:4])}?" if close else ""
    raise UnknownGameError(
        f"unknown game {name!r}; {hint or 'valid games are the 50 of Table 2:'} "
        f"(all: {', '.join(names)})"
    )
