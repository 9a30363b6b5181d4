"""Running observation statistics for an MLP policy (the paper's MuJoCo networks), exact under
any merge order.

Paper §4.1 (arXiv:1703.03864): the MuJoCo networks see normalised observations. The reference
code, openai/evolution-strategies-starter, keeps them in ``es_distributed/es.py`` (``RunningStat``):
a cumulative sum, sum of squares and count of the observations seen in a fraction of the training
rollouts (``calc_obstat_prob`` = 0.01 in ``configurations/humanoid.json``). The master's statistic
starts with ``sum = 0``, ``sumsq = eps``, ``count = eps`` (eps = 1e-2); each worker sends the
per-dimension increments of its rollouts (``ob_sum``, ``ob_sumsq``, ``ob_count``; never
parameters); the policy then sees ``clip((obs - mean) / std, -5, 5)`` with

    mean = sum / count
    std  = sqrt(max(sumsq / count - mean**2, 1e-2))

(``RunningStat.mean`` / ``.std`` there, ``MujocoPolicy`` in ``es_distributed/policies.py``).

What differs here, on purpose: the reference adds float32 arrays, so its totals depend on the
order and grouping in which increments arrive. This module stores every total *exactly*, as
Python integers in fixed point (``sum`` and ``count`` in units of 2**-1074, the smallest positive
float64; ``sumsq`` in units of 2**-2148), so that every finite float64 observation and its square
are represented without rounding. Addition of such integers is associative and commutative, hence:

    Guarantee: for any partition of the observations into increments and any merge order, the
    merged ``ObStat`` is equal field by field (``==``) to one accumulator that saw every
    observation, and ``mean()`` / ``std()`` are bit-identical. The only rounding happens once,
    in ``mean()`` / ``std()``, which compute the exact rational value (no cancellation in the
    variance) and round it to float64, then to float32.

Replicas can therefore merge in replica order, arrival order or any other; "replica order" is
still the documented convention. The values differ from the reference's float32 ones only by
that rounding (a relative 1e-7 or so).
"""

from __future__ import annotations

import math
import operator
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, cast

import numpy as np

from es_atari.blocks.obstat_sums import (
    _SUM_BYTES,
    _SUMSQ_BYTES,
    Packed,
    _add_packed_kernel,
    _carry_bytes,
    _pack_columns,
    _unpack_totals,
)

# Fixed-point scales: x * 2**SUM_SHIFT is an integer for every finite float64 x, and
# x * x * 2**SUMSQ_SHIFT is an integer for the exact (unrounded) square of every such x.
SUM_SHIFT = 1074
SUMSQ_SHIFT = 2 * SUM_SHIFT
EPS = 1e-2  # reference: RunningStat(shape, eps=1e-2) in run_master, es_distributed/es.py
VAR_FLOOR = 1e-2  # reference: np.maximum(sumsq / count - mean**2, 1e-2) in RunningStat.std


def _fixed(x: float, shift: int) -> int:
    """The exact value ``x * 2**shift`` as an int (x finite; shift large enough)."""
    n, d = float(x).as_integer_ratio()  # d is a power of two, at most 2**1074
    return n << (shift - (d.bit_length() - 1))


def _fixed_square(x: float) -> int:
    """The exact value ``x * x * 2**SUMSQ_SHIFT`` as an int."""
    n, d = float(x).as_integer_ratio()
    return (n * n) << (SUMSQ_SHIFT - 2 * (d.bit_length() - 1))


@dataclass(frozen=True)
class ObNorm:
    """The normalisation the policy applies: ``clip((obs - mean) / std, -clip, clip)``.

    ``mean`` and ``std`` are float32 vectors, as the reference's ``ob_mean`` / ``ob_std``
    variables (``MujocoPolicy._initialize`` in ``es_distributed/policies.py``).
    """

    mean: np.ndarray
    std: np.ndarray

    @classmethod
    def identity(cls, dim: int) -> ObNorm:
        """Mean 0, std 1: what ``ObStat.initial(dim).normalization()`` also gives."""
        return cls(np.zeros(dim, np.float32), np.ones(dim, np.float32))


class ObStat:
    """Exact running sums of observations: ``sum``, ``sumsq`` (per dimension) and ``count``.

    Fields are fixed-point integers: ``sum[i] = Σ x_i * 2**1074``, ``sumsq[i] = Σ x_i**2 *
    2**2148``, ``count = n * 2**1074`` (n may be fractional: the master's prior count is 1e-2).
    Build them with ``zeros``, ``initial`` or ``from_observations``; combine with ``+`` or
    ``merge``. Immutable, compared and hashed by value, picklable, and ``to_dict`` gives
    JSON-safe plain ints.

    An increment from ``from_observations`` keeps its totals packed (``Packed``, about a tenth
    of the integers' pickled size) until ``sum`` or ``sumsq`` is first read: a rollout's worker
    sends it packed, and the integers are made where the increments are merged.
    """

    __slots__ = ("_packed", "_sum", "_sumsq", "count")
    # Set once, by object.__setattr__ (the class refuses attribute assignment): either the
    # totals (`_sum`, `_sumsq`) or, until first read, their packed form (`_packed`).
    _packed: Packed | None
    _sum: tuple[int, ...] | None
    _sumsq: tuple[int, ...] | None
    count: int

    def __init__(self, sum: tuple[int, ...], sumsq: tuple[int, ...], count: int) -> None:
        sum, sumsq = tuple(sum), tuple(sumsq)
        if len(sum) != len(sumsq):
            raise ValueError(f"sum has {len(sum)} dimensions, sumsq {len(sumsq)}")
        if count < 0:
            raise ValueError("count must be >= 0")
        _set = object.__setattr__
        _set(self, "_sum", sum)
        _set(self, "_sumsq", sumsq)
        _set(self, "count", count)
        _set(self, "_packed", None)

    @classmethod
    def _of_packed(cls, packed: Packed, count: int) -> ObStat:
        out = cls.__new__(cls)
        _set = object.__setattr__
        _set(out, "_sum", None)
        _set(out, "_sumsq", None)
        _set(out, "count", count)
        _set(out, "_packed", packed)
        return out

    def _unpack(self) -> None:
        assert self._packed is not None, "called only while the totals are packed"
        raw_sum, sum_spans, raw_sumsq, sumsq_spans = self._packed
        object.__setattr__(self, "_sum", _unpack_totals(raw_sum, sum_spans))
        object.__setattr__(self, "_sumsq", _unpack_totals(raw_sumsq, sumsq_spans))
        object.__setattr__(self, "_packed", None)

    def _totals(self) -> tuple[tuple[int, ...], tuple[int, ...]]:
        if self._sum is None or self._sumsq is None:
            self._unpack()
        assert self._sum is not None and self._sumsq is not None, "_unpack sets them"
        return self._sum, self._sumsq

    @property
    def sum(self) -> tuple[int, ...]:
        return self._totals()[0]

    @property
    def sumsq(self) -> tuple[int, ...]:
        return self._totals()[1]

    def __setattr__(self, name: str, value: object) -> None:
        raise AttributeError(f"ObStat is immutable: cannot set {name!r}")

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"ObStat is immutable: cannot delete {name!r}")

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, ObStat):
            return NotImplemented
        return (self.count, self.sum, self.sumsq) == (other.count, other.sum, other.sumsq)

    def __hash__(self) -> int:
        return hash((self.sum, self.sumsq, self.count))

    def __repr__(self) -> str:
        return f"ObStat(sum={self.sum!r}, sumsq={self.sumsq!r}, count={self.count!r})"

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        if self._packed is not None:
            return ObStat._of_packed, (self._packed, self.count)
        return ObStat, (self._sum, self._sumsq, self.count)

    # --- construction ------------------------------------------------------------------------

    @classmethod
    def zeros(cls, dim: int) -> ObStat:
        """An empty increment: what a worker starts a task with (reference: ``eps=0.``)."""
        return cls((0,) * dim, (0,) * dim, 0)

    @classmethod
    def initial(cls, dim: int, eps: float = EPS) -> ObStat:
        """The master's starting statistic: sum 0, sumsq eps, count eps (reference eps 1e-2).

        Mean 0 and std 1 until observations arrive (sumsq / count - 0 = 1).
        """
        if not math.isfinite(eps) or eps < 0:
            raise ValueError(f"eps must be finite and >= 0, got {eps}")
        sq = _fixed(eps, SUMSQ_SHIFT)
        return cls((0,) * dim, (sq,) * dim, _fixed(eps, SUM_SHIFT))

    @classmethod
    def from_observations(cls, obs: np.ndarray) -> ObStat:
        """The exact increment of a (T, dim) array of observations (T = 0 allowed).

        Observations are taken as float64 (MuJoCo's own type); they must be finite.
        """
        a = np.asarray(obs, dtype=np.float64)
        if a.ndim != 2:
            raise ValueError(f"observations must be (T, dim), got shape {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError("observations must be finite")
        return cls._of_packed(_pack_columns(a), a.shape[0] << SUM_SHIFT)

    # --- combination -------------------------------------------------------------------------

    @property
    def dim(self) -> int:
        return len(self.sum)

    def __add__(self, other: ObStat) -> ObStat:
        if not isinstance(other, ObStat):
            return NotImplemented
        if other.dim != self.dim:
            raise ValueError(f"cannot add a {other.dim}-dim ObStat to a {self.dim}-dim one")
        return ObStat(  # the lengths are equal (dim): map needs no strict check
            tuple(map(operator.add, self.sum, other.sum)),
            tuple(map(operator.add, self.sumsq, other.sumsq)),
            self.count + other.count,
        )

    # --- read-outs ---------------------------------------------------------------------------

    @property
    def n(self) -> float:
        """The count as a float (number of observations, plus the prior eps if any)."""
        return self.count / (1 << SUM_SHIFT)

    def mean64(self) -> np.ndarray:
        """``sum / count``, the exact quotient rounded once to float64."""
        if self.count == 0:
            raise ValueError("mean of an empty ObStat")
        return np.array([s / self.count for s in self.sum], dtype=np.float64)

    def var64(self) -> np.ndarray:
        """``sumsq / count - mean**2`` computed exactly, rounded once to float64 (no floor)."""
        if self.count == 0:
            raise ValueError("variance of an empty ObStat")
        c = self.count
        # sumsq/2**2148 / (c/2**1074) - (s/c)**2 = (q*c - s*s*2**1074) / (c*c*2**1074)
        den = (c * c) << SUM_SHIFT
        return np.array(
            [
                ((q * c) - ((s * s) << SUM_SHIFT)) / den
                for s, q in zip(self.sum, self.sumsq, strict=True)
            ],
            dtype=np.float64,
        )

    def mean(self) -> np.ndarray:
        """The reference's ``RunningStat.mean``, as float32."""
        return self.mean64().astype(np.float32)

    def std(self) -> np.ndarray:
        """The reference's ``RunningStat.std``: ``sqrt(max(var, 1e-2))``, as float32."""
        return np.sqrt(np.maximum(self.var64(), VAR_FLOOR)).astype(np.float32)

    def normalization(self) -> ObNorm:
        """The (mean, std) pair the policy uses; compute it once per generation."""
        return ObNorm(self.mean(), self.std())

    # --- serialisation -----------------------------------------------------------------------

    def to_dict(self) -> dict[str, object]:
        """Plain ints in lists (JSON keeps Python ints exact at any size)."""
        return {"sum": list(self.sum), "sumsq": list(self.sumsq), "count": self.count}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ObStat:
        return cls(
            tuple(int(x) for x in d["sum"]),
            tuple(int(x) for x in d["sumsq"]),
            int(d["count"]),
        )

    def record(self) -> dict[str, object]:
        """What a run writes beside its final theta: the exact statistics (`from_record` reads
        them back) and, for a reader, the count, mean and std they give."""
        norm = self.normalization()
        return {
            "count": self.n,  # observations recorded, plus the prior 1e-2
            "mean": norm.mean.tolist(),
            "std": norm.std.tolist(),
            "exact": self.to_dict(),
        }

    @classmethod
    def from_record(cls, record: dict[str, Any]) -> ObStat:
        return cls.from_dict(record["exact"])

    # --- as a kind's state between generations (es_atari/core/checkpoint.py DriverState) ---------

    def to_state(self) -> dict[str, Any]:
        return {STATE_KEY: self.to_dict()}

    @classmethod
    def of_state(cls, kind_state: dict[str, Any] | None, dim: int) -> ObStat:
        """The statistics a kind's state holds; None (a fresh run): the reference's prior."""
        return cls.initial(dim) if kind_state is None else cls.from_dict(kind_state[STATE_KEY])


STATE_KEY = "obstat"  # under which a kind's state holds them (MuJoCo's checkpoints since 2026-12)


def merge(base: ObStat, increments: Iterable[ObStat | None]) -> ObStat:
    """``base`` plus each increment (``None``: a task that recorded nothing).

    The convention is replica order (then rollout order within a replica), as the reference's
    master calls ``ob_stat.increment`` per result; since the sums are exact the result does not
    depend on it, which lets the packed increments (``from_observations``'s, as the workers
    send them) be added all at once in their packed form (``_sum_packed``), with one Python
    integer per total at the end rather than per increment.
    """
    out = base
    packed = []
    for inc in increments:
        if inc is None:
            continue
        if inc._packed is not None:
            packed.append(inc)
        else:
            out = out + inc
    return out + _sum_packed(packed, out.dim) if packed else out


def _sum_packed(stats: list[ObStat], dim: int) -> ObStat:
    """The sum of packed ``ObStat``s (``_of_packed``), exactly: their bytes added per byte
    position in int64 (each below 2**8, far fewer than 2**55 increments), carried once."""
    packs = cast("list[Packed]", [st._packed for st in stats])  # merge passes packed ones only
    totals = []
    for which, width in ((0, _SUM_BYTES), (2, _SUMSQ_BYTES)):
        raws = [p[which] for p in packs]
        spans = np.stack([np.frombuffer(p[which + 1], np.int32) for p in packs]).reshape(
            len(stats), -1, 2
        )
        if spans.shape[1] != dim:
            raise ValueError(f"cannot add a {spans.shape[1]}-dim ObStat to a {dim}-dim one")
        starts = np.cumsum([0] + [len(r) for r in raws[:-1]], dtype=np.int64)
        acc = np.zeros((dim, width + 1), np.int64)
        _add_packed_kernel(np.frombuffer(b"".join(raws), np.uint8), spans, starts, acc)
        out = np.empty((dim, width + 2), np.uint8)
        _carry_bytes(acc, out)
        raw = out.tobytes()
        row = width + 2
        totals.append(
            tuple(
                int.from_bytes(raw[at : at + row], "little", signed=True)
                for at in range(0, dim * row, row)
            )
        )
    return ObStat(totals[0], totals[1], sum(st.count for st in stats))
