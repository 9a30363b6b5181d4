"""The classic-control tasks: gymnasium's ids, and the sizes a run's network is built from, so
that the driver knows theta's size without making an env (gymnasium's classic_control docs,
each env's observation_space and action_space)."""

from __future__ import annotations

from dataclasses import dataclass

from es_atari.core.names import task_key


@dataclass(frozen=True)
class ClassicTask:
    name: str
    env_id: str
    ob_dim: int
    actions: int | None  # discrete: how many (the policy takes the argmax); None: continuous
    ac_low: tuple[float, ...] = ()  # continuous only: the action bounds
    ac_high: tuple[float, ...] = ()
    max_episode_steps: int = 500  # the id's TimeLimit (gymnasium's registration)

    @property
    def slug(self) -> str:
        return self.name

    @property
    def ac_dim(self) -> int:
        return self.actions if self.actions is not None else len(self.ac_low)


TASKS: dict[str, ClassicTask] = {
    t.name: t
    for t in (
        ClassicTask("CartPole", "CartPole-v1", 4, 2),
        ClassicTask("Acrobot", "Acrobot-v1", 6, 3),
        ClassicTask("Pendulum", "Pendulum-v1", 3, None, (-2.0,), (2.0,), 200),
    )
}


def task(name: str) -> ClassicTask:
    """The task `name` names (CartPole, cartpole, CartPole-v1); KeyError if none."""
    key = task_key(name)
    for t in TASKS.values():
        if key in (task_key(t.name), task_key(t.env_id)):
            return t
    raise KeyError(name)
