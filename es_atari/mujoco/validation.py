"""The MuJoCo kind's config rules (`Kind.validate`): the task, the MLP policy's keys and the
reference's batch rule; the rules every kind shares are es_atari/core/validation.py's."""

from __future__ import annotations

from es_atari.blocks.mlp import parse_ac_bins
from es_atari.core.config import Config
from es_atari.core.validation import Checks
from es_atari.mujoco.config import MUJOCO
from es_atari.mujoco.tasks import ControlTask


def validate(cfg: Config, c: Checks, target: ControlTask) -> None:
    """Check the MuJoCo keys (after the shared ones of seed and budget)."""
    need, integer, number = c.need, c.integer, c.number
    env, pol, es = cfg.env, cfg.policy, cfg.es
    need(env.kind == MUJOCO, "env.kind", env.kind, MUJOCO)
    if env.max_episode_steps is not None:
        integer("env.max_episode_steps", env.max_episode_steps, 1)
    need(pol.name == "mlp", "policy.name", pol.name, "mlp")
    need(
        all(isinstance(h, int) and h >= 1 for h in pol.hidden),
        "policy.hidden",
        list(pol.hidden),
        "a list of integers >= 1 ([]: a linear policy)",
    )
    try:
        parse_ac_bins(pol.ac_bins)
    except ValueError:
        need(False, "policy.ac_bins", pol.ac_bins, "null (the task's own), continuous:, uniform:K")
    noise_std = pol.ac_noise_std
    number("policy.ac_noise_std", noise_std, ">= 0", noise_std >= 0)

    c.even("es.population", es.population, "the most training episodes a batch may hold")
    integer("es.episodes_per_batch", es.episodes_per_batch, 1, es.population)
    integer("es.timesteps_per_batch", es.timesteps_per_batch, 1)
    c.even("es.wave_episodes", es.wave_episodes, "whole antithetic pairs: a batch holds a multiple")
    p = es.calc_obstat_prob
    number("es.calc_obstat_prob", p, "0 <= p <= 1", 0 <= p <= 1)
    number("es.reward_shift", es.reward_shift, ">= 0", es.reward_shift >= 0)
