from __future__ import annotations

import hashlib
import multiprocessing as mp

import numpy as np

from es_atari.noise import NoiseTable, build_values, ensure_table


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
