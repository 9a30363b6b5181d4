"""The classic-control kind's config rules (`Kind.validate`); the rules every kind shares are
es_atari/core/validation.py's."""

from __future__ import annotations

from es_atari.classic.config import CLASSIC
from es_atari.classic.tasks import ClassicTask
from es_atari.core.config import Config
from es_atari.core.validation import Checks


def validate(cfg: Config, c: Checks, target: ClassicTask) -> None:
    env, pol, es = cfg.env, cfg.policy, cfg.es
    c.need(env.kind == CLASSIC, "env.kind", env.kind, CLASSIC)
    if env.max_episode_steps is not None:
        c.integer("env.max_episode_steps", env.max_episode_steps, 1)
    c.need(pol.name == "classic_mlp", "policy.name", pol.name, "classic_mlp")
    c.need(
        all(isinstance(h, int) and h >= 1 for h in pol.hidden),
        "policy.hidden",
        list(pol.hidden),
        "a list of integers >= 1 ([]: a linear policy)",
    )
    c.number("policy.ac_noise_std", pol.ac_noise_std, ">= 0", pol.ac_noise_std >= 0)
    c.even("es.population", es.population, "the training episodes of a generation")
    p = es.calc_obstat_prob
    c.number("es.calc_obstat_prob", p, "0 <= p <= 1", 0 <= p <= 1)
