"""The exact sums of es_atari/blocks/obstat.py in numba: a rollout's column sums and sums of
squares as fixed-point integers (``_pack_columns``, packed as bytes), and the sum of many packed
increments at once (``_add_packed_kernel``, ``_carry_bytes``). Integer arithmetic only, so every
result is exact; ``ObStat`` turns the bytes into Python integers.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# The exact column sums, in numba (``_exact_column_sums``). A finite float64 with exponent bits
# E and fraction bits F is x = M * 2**(s - 1074), where M = F + 2**52 and s = E - 1 for a normal
# number, M = F and s = 0 for a subnormal (IEEE 754-2008 §3.4): so x * 2**1074 = M * 2**s and
# x * x * 2**2148 = M**2 * 2**(2s), integers. The entries of a column are first summed in int64
# per s ("bins"), then each bin is added into base-2**30 limbs at its shift.
_RADIX = 30  # bits a limb digit holds; a limb can take 2**32 such additions within int64
_DIGIT = (1 << _RADIX) - 1
_HALF = 26  # M = H * 2**26 + L with M < 2**53: H**2, 2HL and L**2 are each below 2**55 ...
_CHUNK_ROWS = 1 << 8  # ... so a bin takes 2**8 rows of them below 2**63, then it is flushed
_BINS = 2046  # s = 0 .. 2045
_CARRY_BITS = 64  # room above a column's largest term for its carries (2**63 rows) and sign
_SUM_LIMBS = (_BINS + 53 + _CARRY_BITS) // _RADIX + 2
_SUMSQ_LIMBS = (2 * _BINS + 106 + _CARRY_BITS) // _RADIX + 2
_SUM_BYTES = _SUM_LIMBS * _RADIX // 8 + 2  # a column's total as bytes, with the sign's byte
_SUMSQ_BYTES = _SUMSQ_LIMBS * _RADIX // 8 + 2


@njit(cache=True, nogil=True, inline="always")
def _add_shifted(limbs: np.ndarray, v: int, shift: int) -> None:
    """limbs += v * 2**shift, for |v| < 2**63 (limb i holds digit i, worth 2**(30 i))."""
    neg = v < 0
    if neg:
        v = -v
    i = shift // _RADIX
    offset = shift - i * _RADIX
    w = (v & ((1 << (_RADIX - offset)) - 1)) << offset
    v >>= _RADIX - offset
    limbs[i] += -w if neg else w
    while v:
        i += 1
        w = v & _DIGIT
        v >>= _RADIX
        limbs[i] += -w if neg else w


@njit(cache=True, nogil=True)
def _pack(limbs: np.ndarray, lo: int, n: int, out: np.ndarray, at: int) -> tuple[int, int]:
    """Carry limbs[lo:lo + n] into digits (zeroing them) and write the integer they hold as
    little-endian two's complement bytes, byte j of the integer at out[at + j], from the byte
    of bit 30 lo on; returns the (first, end) bytes written, relative to ``at``. The caller
    leaves room above the largest term, so the final carry is 0 or -1: the sign."""
    bit = lo * _RADIX
    k = at + bit // 8
    first = k - at
    nbits = bit % 8  # the bits of bit 30 lo's byte below it are zero: the integer is a
    acc = 0  # multiple of 2**(30 lo)
    carry = 0
    for i in range(lo, lo + n):
        t = limbs[i] + carry
        limbs[i] = 0
        carry = t >> _RADIX  # floor division: the digit, t & _DIGIT, is in [0, 2**30)
        acc |= (t & _DIGIT) << nbits
        nbits += _RADIX
        while nbits >= 8:
            out[k] = acc & 0xFF
            acc >>= 8
            nbits -= 8
            k += 1
    fill = 0xFF if carry < 0 else 0
    if nbits > 0:
        out[k] = (acc | (fill << nbits)) & 0xFF
        k += 1
    out[k] = fill
    return first, k + 1 - at


@njit(cache=True, nogil=True)
def _column_sums_kernel(
    cols: np.ndarray,
    sums: np.ndarray,
    sum_span: np.ndarray,
    sumsq: np.ndarray,
    sumsq_span: np.ndarray,
) -> tuple[int, int]:
    """Per column of ``cols`` ((dim, rows), the float64 bits as int64), its fixed-point sum and
    sum of squares as bytes (``_pack``), one column after the other in ``sums`` / ``sumsq``
    (room for ``_SUM_BYTES`` / ``_SUMSQ_BYTES`` a column); ``*_span[c]`` gets column c's (end,
    first): its bytes end at ``end`` (they start where column c - 1's end) and are the
    integer's from byte ``first`` on, the bytes below being zero. Returns the bytes used."""
    dim, rows = cols.shape
    at_sum = at_sumsq = 0
    bin_m = np.zeros(_BINS, np.int64)
    bin_hh = np.zeros(_BINS, np.int64)
    bin_hl = np.zeros(_BINS, np.int64)
    bin_ll = np.zeros(_BINS, np.int64)
    used = np.zeros(_BINS, np.bool_)
    touched = np.empty(_CHUNK_ROWS, np.int64)
    sum_limbs = np.zeros(_SUM_LIMBS, np.int64)
    sumsq_limbs = np.zeros(_SUMSQ_LIMBS, np.int64)
    for c in range(dim):
        col = cols[c]
        s_min, s_max = _BINS, -1
        for start in range(0, rows, _CHUNK_ROWS):
            n_touched = 0
            for r in range(start, min(start + _CHUNK_ROWS, rows)):
                b = col[r]
                if b & 0x7FFFFFFFFFFFFFFF == 0:
                    continue  # +0 or -0
                e = (b >> 52) & 0x7FF
                m = b & 0xFFFFFFFFFFFFF
                s = 0
                if e > 0:
                    m |= 1 << 52
                    s = e - 1
                if not used[s]:
                    used[s] = True
                    touched[n_touched] = s
                    n_touched += 1
                h = m >> _HALF
                low = m & ((1 << _HALF) - 1)
                bin_m[s] += -m if b < 0 else m
                bin_hh[s] += h * h
                bin_hl[s] += 2 * h * low
                bin_ll[s] += low * low
            for t in range(n_touched):
                s = touched[t]
                s_min, s_max = min(s_min, s), max(s_max, s)
                _add_shifted(sum_limbs, bin_m[s], s)
                _add_shifted(sumsq_limbs, bin_hh[s], 2 * s + 2 * _HALF)
                _add_shifted(sumsq_limbs, bin_hl[s], 2 * s + _HALF)
                _add_shifted(sumsq_limbs, bin_ll[s], 2 * s)
                used[s] = False
                bin_m[s] = bin_hh[s] = bin_hl[s] = bin_ll[s] = 0
        if s_max < 0:  # zeros only: no bytes, the integer 0
            sum_span[c, 0], sum_span[c, 1] = at_sum, 0
            sumsq_span[c, 0], sumsq_span[c, 1] = at_sumsq, 0
            continue
        lo = s_min // _RADIX
        hi = min((s_max + 53 + _CARRY_BITS) // _RADIX + 1, _SUM_LIMBS)
        base = at_sum - lo * _RADIX // 8  # so that its first byte lands at at_sum
        first, end = _pack(sum_limbs, lo, hi - lo, sums, base)
        at_sum = base + end
        sum_span[c, 0], sum_span[c, 1] = at_sum, first
        lo = 2 * s_min // _RADIX
        hi = min((2 * s_max + 106 + _CARRY_BITS) // _RADIX + 1, _SUMSQ_LIMBS)
        base = at_sumsq - lo * _RADIX // 8
        first, end = _pack(sumsq_limbs, lo, hi - lo, sumsq, base)
        at_sumsq = base + end
        sumsq_span[c, 0], sumsq_span[c, 1] = at_sumsq, first
    return at_sum, at_sumsq


# A rollout's totals as ``_column_sums_kernel`` leaves them: per total (sums, then sums of
# squares), (bytes, spans), spans an int32 (dim, 2) array's bytes of (end, first) per column.
Packed = tuple[bytes, bytes, bytes, bytes]


def _pack_columns(a: np.ndarray) -> Packed:
    """The fixed-point column sums of ``a`` (finite float64, (rows, dim)) and of its squares,
    packed (``Packed``): exact integer arithmetic in numba, no Python integer yet."""
    cols = np.ascontiguousarray(np.asarray(a, dtype=np.float64).T).view(np.int64)
    dim = cols.shape[0]
    sums = np.empty(dim * _SUM_BYTES, np.uint8)
    sumsq = np.empty(dim * _SUMSQ_BYTES, np.uint8)
    sum_span = np.empty((dim, 2), np.int64)
    sumsq_span = np.empty((dim, 2), np.int64)
    n_sum, n_sumsq = _column_sums_kernel(cols, sums, sum_span, sumsq, sumsq_span)
    return (
        sums[:n_sum].tobytes(),
        sum_span.astype(np.int32).tobytes(),
        sumsq[:n_sumsq].tobytes(),
        sumsq_span.astype(np.int32).tobytes(),
    )


def _unpack_totals(raw: bytes, spans: bytes) -> tuple[int, ...]:
    """One total per column from ``_pack_columns``'s bytes: one ``int.from_bytes`` each."""
    out = []
    start = 0
    for end, first in np.frombuffer(spans, np.int32).reshape(-1, 2).tolist():
        out.append(int.from_bytes(raw[start:end], "little", signed=True) << (8 * first))
        start = end
    return tuple(out)


def _exact_column_sums(a: np.ndarray) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """The fixed-point column sums of ``a`` and of its squares, equal to summing ``_fixed`` and
    ``_fixed_square`` of every entry."""
    raw_sum, sum_spans, raw_sumsq, sumsq_spans = _pack_columns(a)
    return _unpack_totals(raw_sum, sum_spans), _unpack_totals(raw_sumsq, sumsq_spans)


@njit(cache=True, nogil=True)
def _add_packed_kernel(
    raw: np.ndarray, spans: np.ndarray, starts: np.ndarray, acc: np.ndarray
) -> None:
    """acc[c, j] += byte j of increment k's column c total, for every increment: ``raw`` holds
    the increments' packed bytes one after the other (increment k's from ``starts[k]``), and
    ``spans`` their (n, dim, 2) (end, first) pairs. A negative total (two's complement: its top
    byte's high bit set) of L bytes from byte ``first`` is its bytes' unsigned value less
    2**(8 (first + L))."""
    n, dim = spans.shape[0], spans.shape[1]
    for k in range(n):
        start = starts[k]
        for c in range(dim):
            end = starts[k] + spans[k, c, 0]
            first = spans[k, c, 1]
            length = end - start
            if length > 0:
                for j in range(length):
                    acc[c, first + j] += raw[start + j]
                if raw[end - 1] >= 0x80:
                    acc[c, first + length] -= 1
            start = end


@njit(cache=True, nogil=True)
def _carry_bytes(acc: np.ndarray, out: np.ndarray) -> None:
    """Each row of ``acc`` (byte-weighted int64 sums) as little-endian two's complement bytes in
    the same row of ``out``, one byte longer: the final carry, 0 or -1, is the sign."""
    dim, width = acc.shape
    for c in range(dim):
        carry = 0
        for j in range(width):
            t = acc[c, j] + carry
            out[c, j] = t & 0xFF
            carry = t >> 8  # floor division
        out[c, width] = 0xFF if carry < 0 else 0
