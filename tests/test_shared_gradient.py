"""The update's gradient computed once per machine, its entries divided among the machine's
workers (es_atari/core/shared_gradient.py): the same values bit for bit, and a file that cannot
make an update wrong, only slower."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from es_atari.core import shared_gradient, strategy
from es_atari.core.backends import make_backend
from es_atari.core.shared_gradient import SharedGradient, part_range, segment_path, tag_of

from .test_strategy import ArrayNoise, params
from .workers import Counter, restart

DIM = 1000


def _generation(seed: int = 0):
    rng = np.random.default_rng(seed)
    noise = ArrayNoise(rng.standard_normal(5000).astype(np.float32))
    p = params(population=40, gradient_block=64)
    indices = strategy.ask(p, 3, 5000, DIM)
    returns = rng.normal(size=(20, 2)).round(1)  # ties too
    return noise, p, indices, returns


def _compute(noise, p, indices, returns):
    def compute(lo: int, hi: int) -> np.ndarray:
        return strategy.estimate_gradient(returns, indices, noise, DIM, p, lo, hi)

    return compute


@pytest.mark.parametrize("parts", [1, 2, 3, 7, 64])
def test_parts_cover_every_entry_once_on_cache_lines(parts):
    ranges = [part_range(DIM, j, parts) for j in range(parts)]
    assert ranges[0][0] == 0 and ranges[-1][1] == DIM
    assert all(a[1] == b[0] for a, b in itertools.pairwise(ranges))
    assert all(lo % shared_gradient.ALIGN == 0 for lo, _ in ranges)


@pytest.mark.parametrize("parts", [1, 3, 8])
def test_a_gradient_computed_in_parts_is_the_whole_one_bit_for_bit(tmp_path, parts):
    noise, p, indices, returns = _generation()
    whole = strategy.estimate_gradient(returns, indices, noise, DIM, p)
    tag = tag_of(3, indices, returns)
    writers = [SharedGradient(tmp_path / "g", DIM) for _ in range(parts)]  # one per worker
    for j, writer in enumerate(reversed(writers)):
        writer.write(tag, parts - 1 - j, parts, _compute(noise, p, indices, returns))
    got = SharedGradient(tmp_path / "g", DIM).read(tag)
    assert got is not None and got.tobytes() == whole.tobytes()
    # and the update taken with it is the update a worker takes alone
    state = strategy.init_state(np.linspace(-1, 1, DIM, dtype=np.float32))
    alone, _ = strategy.tell(state, p, noise, indices, returns)
    shared, _ = strategy.tell(state, p, noise, indices, returns, gradient=got)
    assert strategy.sha256_of(alone.theta) == strategy.sha256_of(shared.theta)


def test_a_part_missing_stale_damaged_or_of_another_generation_is_never_read(tmp_path):
    noise, p, indices, returns = _generation()
    compute = _compute(noise, p, indices, returns)
    tag = tag_of(3, indices, returns)
    g = SharedGradient(tmp_path / "g", DIM)
    assert g.read(tag) is None  # a new file: nothing in it
    g.write(tag, 0, 2, compute)
    assert g.read(tag) is None  # part 1 of 2 missing
    g.write(tag, 1, 2, compute)
    assert g.read(tag) is not None
    assert g.read(tag_of(4, indices, returns)) is None  # another generation's tag
    g.values[DIM - 1] += 1.0  # a value changed after it was written (a torn or foreign write)
    assert g.read(tag) is None
    g.write(tag, 1, 2, compute)
    g.write(tag_of(9, indices, returns), 1, 2, compute)  # another run wrote part 1
    assert g.read(tag) is None
    g.write(tag, 0, 3, compute)  # a machine that now has 3 workers, 1 of 3 written
    assert g.read(tag) is None


def test_files_are_named_by_run_machine_and_dimension(tmp_path):
    a = segment_path(str(tmp_path / "run"), "node-a", DIM)
    assert a == segment_path(str(tmp_path / "run"), "node-a", DIM)
    others = {
        segment_path(str(tmp_path / "other"), "node-a", DIM),
        segment_path(str(tmp_path / "run"), "node-b", DIM),
        segment_path(str(tmp_path / "run"), "node-a", DIM + 1),
    }
    assert a not in others and len(others) == 3


def test_pool_split_numbers_the_machines_workers_and_is_not_replayed(tmp_path):
    backend = make_backend("pool", Counter, 3, max_failures=1, restart=restart)
    try:
        assert backend.broadcast("add", 5) == [5, 5, 5]
        assert backend.split("part", "") == [(j, 3, "pool") for j in range(3)]
        # a worker that dies during a split: its replacement does its part
        assert backend.split("part", str(tmp_path / "die")) == [(j, 3, "pool") for j in range(3)]
        assert backend.failures() == 1
        # the replacement replayed the broadcast, not the splits: it is at the others' state
        assert backend.broadcast("add", 1) == [6, 6, 6]
    finally:
        backend.close()


def test_serial_split_is_one_part():
    backend = make_backend("serial", Counter, 1)
    try:
        assert backend.split("part", "") == [(0, 1, "serial")]
    finally:
        backend.close()


def test_replicas_of_one_machine_take_the_update_from_their_shared_gradient(tmp_path, monkeypatch):
    """Two MuJoCo replicas each compute half; both then step without computing a gradient
    (estimate_gradient disabled), to the theta a third replica reaches alone."""
    from es_atari.core import kinds
    from es_atari.core.config import to_config
    from es_atari.core.noise import ensure_table
    from es_atari.core.validation import validate

    from .conftest import make_config
    from .test_mujoco_training import SMOKE

    config = to_config(make_config(*SMOKE))
    game = validate(config)
    noise = config.es.noise
    ensure_table(noise.cache_dir, noise.size, noise.seed)
    factory = kinds.of(config).replica_factory(config, game, tmp_path, None)
    replicas = [factory() for _ in range(3)]
    try:
        dim = replicas[0].state.theta.size
        p = replicas[0].params
        indices = strategy.ask(p, 0, noise.size, dim)
        returns = np.random.default_rng(1).normal(size=(indices.size, 2))
        for part, replica in enumerate(replicas[:2]):
            replica.share_gradient(0, indices, returns, part, 2, "this-machine")
        norm = replicas[2].norm
        alone = replicas[2].tell(0, indices, returns, norm)

        def no_gradient(*args, **kwargs):
            raise AssertionError("the gradient was computed again")

        monkeypatch.setattr(strategy, "estimate_gradient", no_gradient)
        assert [r.tell(0, indices, returns, norm) for r in replicas[:2]] == [alone, alone]
    finally:
        for replica in replicas:
            replica.close()
    assert not segment_path(str(tmp_path), "this-machine", dim).exists()  # removed at close


@pytest.mark.slow
def test_a_pool_run_leaves_no_gradient_file_behind(tmp_path):
    """Each worker closes its replica however it stops, and the replica removes its machine's
    file: runs that come and go must not fill /dev/shm (a container's is often 64 MB)."""
    import json

    from es_atari.core.loop import train

    from .conftest import make_config

    overrides = ("game=Pong", "budget=smoke", "seed=0", "backend=pool", "backend.workers=2")
    run_dir = train(make_config(*overrides, "evaluate.at_end=false"), tmp_path / "run")
    n_params = json.loads((run_dir / "run.json").read_text())["n_params"]
    path = segment_path(str(run_dir), "pool", n_params)
    assert path.parent.is_dir() and not path.exists(), path


def test_a_full_dev_shm_is_said_once_counted_per_generation_and_changes_no_theta(
    tmp_path, monkeypatch, caplog
):
    """The gradient file cannot be made (ENOSPC, as on a full /dev/shm): each tell computes
    the gradient itself, one line says so, and progress.csv counts it each generation."""
    import errno
    import logging

    import pandas as pd

    from es_atari.core.loop import train

    from .conftest import make_config
    from .test_hashes import SMOKE_SHA256

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr("es_atari.core.replica.SharedGradient", full)
    overrides = ("game=Pong", "budget=smoke", "seed=0", "backend=serial", "evaluate.at_end=false")
    with caplog.at_level(logging.WARNING, logger="es_atari"):
        run_dir = train(make_config(*overrides), tmp_path / "run")
    df = pd.read_csv(run_dir / "progress.csv")
    assert df["theta_sha256"].tolist() == SMOKE_SHA256  # the same parameters
    assert df["shared_fallbacks"].tolist() == [1] * len(df)
    said = [r.getMessage() for r in caplog.records if "not shared in memory" in r.getMessage()]
    assert len(said) == 1 and "(No space left on device)" in said[0], said
