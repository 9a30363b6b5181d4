"""The ES update at the paper's population, for `make bench`: in one process, and on a machine's
workers, each computing all of it (as every replica did before the gradient was shared) against
the gradient computed once between them (es_atari/core/shared_gradient.py).

Both run the real code: the replicas are ReplicaCore's, with a random theta of the policy's size
on the config's noise table, driven through the pool backend as training drives them (a split,
then a broadcast of `tell`).
"""

from __future__ import annotations

import functools
import tempfile
import time
from dataclasses import replace
from typing import Any

import numpy as np

from es_atari.core import strategy
from es_atari.core.config import Config, PlayConfig, es_params
from es_atari.core.noise import NoiseTable
from es_atari.core.replica import ReplicaCore


class _NoEnv:
    def close(self) -> None:
        pass


class UpdateReplica(ReplicaCore):
    """A replica that plays nothing: theta at random, the config's noise table."""

    run_state = np.zeros(0, dtype=np.uint8)

    def __init__(self, config: Config, n_params: int, population: int, run_dir: str) -> None:
        self.env = _NoEnv()
        theta = np.random.default_rng(0).standard_normal(n_params).astype(np.float32) * 0.05
        self.start_es(PlayConfig.of(config), theta, None, n_params, run_dir)
        self.params = replace(self.params, population=population)

    def tell_alone(
        self, generation: int, indices: np.ndarray, returns: np.ndarray
    ) -> strategy.TellInfo:
        """The update with the whole gradient computed here, as before it was shared."""
        self.state, info = strategy.tell(self.state, self.params, self.noise, indices, returns)
        return info


def _generation(config: Config, n_params: int, population: int, generation: int) -> tuple:
    params = replace(es_params(config), population=population)
    indices = strategy.ask(params, generation, config.es.noise.size, n_params)
    returns = np.random.default_rng(generation).normal(-20, 1, size=(population // 2, 2)).round()
    return indices, returns


def measure_update(config: Config, n_params: int, population: int, reps: int) -> dict[str, Any]:
    """One ES update (strategy.tell) at `population`, in this process."""
    noise = config.es.noise
    table = NoiseTable.open(noise.cache_dir, noise.size, noise.seed)
    params = replace(es_params(config), population=population)
    rng = np.random.default_rng(0)
    state = strategy.init_state(rng.standard_normal(n_params).astype(np.float32) * 0.05)
    times = []
    for generation in range(reps):
        indices, returns = _generation(config, n_params, population, generation)
        start = time.perf_counter()
        state, _ = strategy.tell(state, params, table, indices, returns)
        times.append(time.perf_counter() - start)
    return {"update_s": float(np.median(times)), "update_s_all": times}


def measure_machine_update(
    config: Config, n_params: int, population: int, workers: int, reps: int
) -> dict[str, Any]:
    """Wall seconds of one update on `workers` pool workers: `before`, each computes the whole
    gradient; `after`, the split (each computes 1/workers of it) and the tell that reads it."""
    from es_atari.core.backends import make_backend

    with tempfile.TemporaryDirectory(prefix="es-bench-update-") as run_dir:
        factory = functools.partial(UpdateReplica, config, n_params, population, run_dir)
        backend = make_backend("pool", factory, workers)
        try:
            before, split, tell, generation = [], [], [], 0
            for _ in range(reps):
                indices, returns = _generation(config, n_params, population, generation)
                start = time.perf_counter()
                infos = backend.broadcast("tell_alone", generation, indices, returns)
                before.append(time.perf_counter() - start)
                assert len(set(infos)) == 1, "replicas disagree"
                generation += 1
                indices, returns = _generation(config, n_params, population, generation)
                start = time.perf_counter()
                backend.split("share_gradient", generation, indices, returns)
                split.append(time.perf_counter() - start)
                start = time.perf_counter()
                infos = backend.broadcast("tell", generation, indices, returns)
                tell.append(time.perf_counter() - start)
                assert len(set(infos)) == 1, "replicas disagree"
                generation += 1
        finally:
            backend.close()
    after = [s + t for s, t in zip(split, tell, strict=True)]
    return {
        "workers": workers,
        "before_s": float(np.median(before)),
        "after_s": float(np.median(after)),
        "after_split_s": float(np.median(split)),
        "after_tell_s": float(np.median(tell)),
        "before_s_all": before,
        "after_s_all": after,
    }
