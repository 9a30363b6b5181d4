from __future__ import annotations

import hashlib
import multiprocessing as mp

import numpy as np
import pytest

from es_atari.core.noise import (
    NoiseTable,
    NoiseTableError,
    build_values,
    checksum_path,
    ensure_table,
    verify_table,
)


def test_chunked_build_is_one_randomstate_stream():
    expected = np.random.RandomState(123).randn(100_003).astype(np.float32)
    got = np.concatenate(list(build_values(100_003, 123, chunk=7_919)))
    np.testing.assert_array_equal(got, expected)


def test_table_file_is_built_once_and_read_only(tmp_path):
    path = ensure_table(tmp_path, 50_000, 123)
    mtime = path.stat().st_mtime_ns
    table = NoiseTable.open(tmp_path, 50_000, 123)
    assert ensure_table(tmp_path, 50_000, 123).stat().st_mtime_ns == mtime  # not rebuilt
    assert isinstance(table.values, np.memmap) and not table.values.flags.writeable
    np.testing.assert_array_equal(
        table.get(10, 5), np.random.RandomState(123).randn(15)[10:15].astype(np.float32)
    )


def _slice_digests(args):
    cache, size, seed, indices = args
    table = NoiseTable.open(cache, size, seed)
    return [hashlib.sha256(table.get(i, 1000).tobytes()).hexdigest() for i in indices]


def test_noise_slices_identical_across_processes(tmp_path):
    size, indices = 200_000, [0, 17, 99_999, 199_000]
    ensure_table(tmp_path, size, 123)
    here = _slice_digests((tmp_path, size, 123, indices))
    with mp.get_context("spawn").Pool(2) as pool:
        there = pool.map(_slice_digests, [(tmp_path, size, 123, indices)] * 2)
    assert there == [here, here]


def _damage(path, offset: int = 4 * 1234) -> None:
    """Same size, other bytes: as a bad sector or an overwrite would leave it."""
    with open(path, "r+b") as f:
        f.seek(offset)
        byte = f.read(1)
        f.seek(offset)
        f.write(bytes([byte[0] ^ 0xFF]))


def test_the_checksum_is_of_the_values_drawn_and_a_damaged_table_is_refused(tmp_path):
    size = 60_000
    path = ensure_table(tmp_path, size, 123)
    drawn = np.random.RandomState(123).randn(size).astype(np.float32).tobytes()
    recorded = checksum_path(tmp_path, size, 123).read_text().strip()
    assert recorded == hashlib.sha256(drawn).hexdigest() == verify_table(tmp_path, size, 123)
    _damage(path)
    assert path.stat().st_size == size * 4
    with pytest.raises(NoiseTableError, match=r"is damaged: its sha256 is") as e:
        verify_table(tmp_path, size, 123)
    assert "\n" not in str(e.value) and "delete it" in str(e.value)
    # a table built before checksums were kept is checked against the values drawn again
    checksum_path(tmp_path, size, 123).unlink()
    with pytest.raises(NoiseTableError, match="is damaged"):
        verify_table(tmp_path, size, 123)
    path.unlink()
    checksum_path(tmp_path, size, 123).unlink()
    ensure_table(tmp_path, size, 123)
    with pytest.raises(NoiseTableError, match=r"differs from the driver's"):
        verify_table(tmp_path, size, 123, expected="0" * 64)


def test_training_refuses_a_damaged_table_in_one_line_before_any_episode(tmp_path):
    from es_atari.core import runlog
    from es_atari.core.loop import train
    from es_atari.core.rundir import TrainingStopped

    from .conftest import make_config

    cache = tmp_path / "cache"
    size = 4_000_000  # the smoke budget's
    _damage(ensure_table(cache, size, 123), offset=4 * (size - 7))
    config = make_config(
        "budget=smoke", "backend=serial", "evaluate.at_end=false", f"es.noise.cache_dir={cache}"
    )
    with pytest.raises(TrainingStopped, match=r"^noise table .* is damaged") as e:
        train(config, tmp_path / "run")
    assert "\n" not in str(e.value)
    assert not (tmp_path / "run" / runlog.PROGRESS_FILE).exists()
    assert runlog.read_json(tmp_path / "run" / runlog.STATUS_FILE)["state"] == "failed"
