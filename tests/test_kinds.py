"""Kinds chosen by one group: `kind=mujoco` is the long form env=mujoco policy=mlp es=mujoco
budget=table1, a budget on the command line still wins, and a target of another kind is
answered with the kind= to add, in one line."""

from __future__ import annotations

import pytest

from es_atari.core import kinds
from es_atari.core.config import ConfigError, to_config
from es_atari.core.validation import validate

from .conftest import make_config, python_m

LONG_FORM = ("env=mujoco", "policy=mlp", "es=mujoco", "budget=table1", "game=Hopper")


def test_kind_mujoco_is_the_long_form():
    assert to_config(make_config("kind=mujoco", "game=Hopper")) == to_config(
        make_config(*LONG_FORM)
    )


def test_a_budget_given_with_the_kind_wins():
    config = to_config(make_config("kind=mujoco", "budget=humanoid_walk", "game=Humanoid"))
    validate(config)
    assert (config.budget.name, config.es.update, config.env.kind) == (
        "humanoid_walk",
        "ars",
        "mujoco",
    )


def test_the_default_kind_is_atari_and_unchanged():
    assert to_config(make_config("kind=atari", "game=Pong")) == to_config(make_config("game=Pong"))


def test_a_target_of_another_kind_names_the_kind_to_add():
    with pytest.raises(ConfigError) as e:
        validate(to_config(make_config("game=Hopper")))
    message = str(e.value)
    assert "add kind=mujoco" in message and "\n" not in message


def test_the_command_line_answers_another_kinds_target_in_one_line():
    out = python_m("es_atari", "game=Hopper", timeout=120)
    assert out.returncode == 2, out.stderr
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "add kind=mujoco" in lines[0] and "Traceback" not in out.stderr


def test_every_kind_but_the_default_names_itself_in_its_env_schema():
    """A saved config says its kind by env.kind (analysis and load_run_config read it): a
    kind's env schema without it would be taken for the default kind's."""
    import dataclasses

    for name in kinds.names():
        if name == kinds.DEFAULT[0]:
            continue
        env = kinds.get(name).schemas["env"][1]
        defaults = {f.name: f.default for f in dataclasses.fields(env)}
        assert defaults.get("kind") == name, f"{env.__name__} lacks kind: str = {name!r}"


def test_a_group_of_another_kind_is_refused_in_one_line_naming_the_kind_preset():
    out = python_m("es_atari", "kind=mujoco", "policy=a3c_ff", "game=Hopper")
    assert out.returncode == 2 and "Traceback" not in out.stderr
    (line,) = out.stderr.strip().splitlines()
    assert "policy=a3c_ff is invalid with env=mujoco" in line and "kind=mujoco (" in line, line


@pytest.mark.parametrize("name", kinds.names())
def test_a_replica_is_handed_what_it_uses_of_the_config_not_the_drivers_groups(name, tmp_path):
    """Every kind's replica factory carries a PlayConfig (target, seed, env, policy, es), so the
    budget, backend, checkpoint and evaluation settings are never pickled to a worker."""
    from es_atari.core.config import PlayConfig

    smoke = {"atari": "budget=smoke", "mujoco": "budget=mujoco_smoke"}.get(
        name, f"budget={name}_smoke"
    )
    game = {"atari": "Pong", "mujoco": "Hopper", "classic": "CartPole"}.get(name)
    if game is None:
        pytest.skip(f"no smoke game known here for kind={name}")
    config = to_config(make_config(f"kind={name}", smoke, f"game={game}"))
    kind = kinds.get(name)
    factory = kind.replica_factory(config, kind.resolve(game), tmp_path, None)
    (spec,) = factory.args
    assert type(spec.config) is PlayConfig and spec.config == PlayConfig.of(config)
    assert not any(hasattr(spec.config, g) for g in ("budget", "backend", "checkpoint", "evaluate"))


def test_a_run_records_the_versions_of_every_kinds_libraries_and_the_core_names_none():
    from importlib import metadata

    from es_atari.core import versions

    recorded = versions.versions()
    for name in kinds.names():
        for package in kinds.get(name).packages:
            assert recorded[package] == metadata.version(package), (name, package)
    assert set(versions.CORE_PACKAGES) <= set(recorded) and "python" in recorded
    assert versions.cluster_versions()["ray"] == metadata.version("ray")
