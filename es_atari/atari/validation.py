"""The Atari kind's config rules (`Kind.validate`): the game, the preprocessing the paper's
protocol fixes, and the A3C FF policy's keys; the rules every kind shares are
es_atari/core/validation.py's."""

from __future__ import annotations

from es_atari.atari.config import PAIR_STARTS
from es_atari.atari.games import Game
from es_atari.atari.policy import FORWARDS, PADDINGS
from es_atari.core.config import Config
from es_atari.core.validation import Checks


def validate(cfg: Config, c: Checks, game: Game) -> None:
    """Check the Atari keys (after the shared ones of seed and budget)."""
    need, integer, number = c.need, c.integer, c.number
    es, env, pol = cfg.es, cfg.env, cfg.policy
    c.even("es.population", es.population, "episodes per generation, in antithetic pairs")
    need(es.pair_starts in PAIR_STARTS, "es.pair_starts", es.pair_starts, ", ".join(PAIR_STARTS))
    integer("env.frame_skip", env.frame_skip, 1)
    integer("env.noop_max", env.noop_max, 0)
    integer("env.frame_stack", env.frame_stack, 1)
    integer("env.max_episode_frames", env.max_episode_frames, 1)
    need(
        env.repeat_action_probability == 0.0,
        "env.repeat_action_probability",
        env.repeat_action_probability,
        "0.0 (the paper's protocol; sticky actions break the determinism Algorithm 2 relies on)",
    )
    need(
        env.screen_size == 84, "env.screen_size", env.screen_size, "84 (the A3C FF network's input)"
    )
    need(pol.name == "a3c_ff", "policy.name", pol.name, "a3c_ff")
    need(pol.padding in PADDINGS, "policy.padding", pol.padding, ", ".join(PADDINGS))
    need(pol.forward in FORWARDS, "policy.forward", pol.forward, ", ".join(FORWARDS))
    integer("policy.refresh_every", pol.refresh_every, 1)
    number("policy.vbn_epsilon", pol.vbn_epsilon, "> 0", pol.vbn_epsilon > 0)
    integer("policy.reference_batch_size", pol.reference_batch_size, 2)
    keep = pol.reference_keep_prob
    number("policy.reference_keep_prob", keep, "0 < p <= 1", 0 < keep <= 1)
