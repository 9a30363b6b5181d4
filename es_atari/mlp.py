"""The MuJoCo policy of the paper: an MLP on a flat float32 theta, in numpy only.

Paper §4.1 (arXiv:1703.03864): a multilayer perceptron with two hidden layers of 64 tanh units;
actions discretised into 10 bins per component for Hopper and Swimmer, continuous elsewhere; no
virtual batch normalisation for MuJoCo. The details follow the reference
code, openai/evolution-strategies-starter, ``es_distributed/policies.py`` (``MujocoPolicy``,
``bins``) and ``es_distributed/tf_util.py`` (``dense``, ``normc_initializer``):

* input ``clip((obs - ob_mean) / ob_std, -5, 5)``, the running statistics of ``es_atari.obstat``;
* hidden layers ``tanh(x @ W + b)``; weights normc-initialised with scale 1.0, biases zero;
* continuous actions: a linear output layer (normc scale 0.01), nothing squashes or clips it;
* ``uniform:K`` actions: the output layer gives ``ac_dim * K`` logits (normc 0.01), read as
  ``(ac_dim, K)``; each dimension takes the argmax bin, and bin ``j`` of dimension ``a`` is the
  value ``low[a] + j / (K - 1) * (high[a] - low[a])``: K evenly spaced values with both action
  bounds among them.

Flat layout (the reference's trainable-variable order, each matrix row-major, i.e. ``[in, out]``
as ``tf_util.dense`` creates it): ``l0/w, l0/b, l1/w, l1/b, ..., out/w, out/b``.

Determinism: ``init`` draws from ``numpy.random.default_rng(seed)`` in layout order, so a seed
gives the same theta on every machine. ``act`` avoids BLAS: each layer is ``numpy.einsum``
(without ``optimize``, so numpy's own loops), which accumulates ``x_j * W[j, k]`` in index order
j for every output unit k (tests/test_mujoco.py checks this against an explicit float32 loop), so
the result does not depend on thread counts or BLAS kernels. Given the same inputs it is
bit-identical run to run on one machine; across CPUs it should be too, except where numpy's
``tanh`` dispatches to a different SIMD implementation, which may differ at the ulp level, so
cross-machine comparisons should allow an ulp.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import pairwise

import numpy as np

from .obstat import ObNorm

OB_CLIP = 5.0  # reference: tf.clip_by_value((o - ob_mean) / ob_std, -5.0, 5.0)
HIDDEN_INIT_STD = 1.0  # reference: U.normc_initializer(1.0) for the hidden layers
OUT_INIT_STD = 0.01  # reference: U.normc_initializer(0.01) for the output layer (both modes)


def parse_ac_bins(ac_bins: str | int | None) -> int | None:
    """The reference's ``ac_bins`` string: ``"continuous:"`` -> None, ``"uniform:10"`` -> 10."""
    if ac_bins is None or isinstance(ac_bins, int):
        k = ac_bins
    else:
        mode, _, arg = str(ac_bins).partition(":")
        if mode == "continuous":
            k = None
        elif mode == "uniform":
            k = int(arg)
        else:
            raise ValueError(f"unsupported ac_bins {ac_bins!r} (continuous: or uniform:K)")
    if k is not None and k < 2:
        raise ValueError(f"uniform bins need K >= 2, got {k}")
    return k


def bin_values(low: np.ndarray, high: np.ndarray, k: int) -> np.ndarray:
    """The (ac_dim, k) table of bin values: ``k`` evenly spaced values from low to high.

    The reference computes ``1 / (k - 1) * j * (high - low) + low`` in float32; this table is
    ``numpy.linspace`` in float64 (which returns both endpoints exactly), cast to float32, so
    bin 0 is exactly ``low`` and bin k-1 exactly ``high``.
    """
    lo = np.asarray(low, dtype=np.float64)
    hi = np.asarray(high, dtype=np.float64)
    if lo.shape != hi.shape or lo.ndim != 1:
        raise ValueError("low and high must be vectors of one shape")
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
        raise ValueError("binned actions need finite action bounds (reference asserts this too)")
    return np.linspace(lo, hi, k, axis=1).astype(np.float32)


@dataclass(frozen=True)
class Layer:
    """One tensor of theta: its reference name, shape and offset in the flat vector."""

    name: str
    shape: tuple[int, ...]
    offset: int

    @property
    def size(self) -> int:
        return int(np.prod(self.shape))


@dataclass(frozen=True)
class MLPSpec:
    """What fixes the network: sizes, action mode and the action bounds."""

    ob_dim: int
    ac_dim: int
    ac_low: tuple[float, ...]
    ac_high: tuple[float, ...]
    hidden: tuple[int, ...] = (64, 64)
    ac_bins: int | None = None  # None: continuous; K: the reference's "uniform:K"

    def __post_init__(self) -> None:
        if self.ob_dim < 1 or self.ac_dim < 1:
            raise ValueError("ob_dim and ac_dim must be >= 1")
        if len(self.ac_low) != self.ac_dim or len(self.ac_high) != self.ac_dim:
            raise ValueError("ac_low and ac_high must have ac_dim entries")
        if any(h < 1 for h in self.hidden):
            raise ValueError("hidden sizes must be >= 1")
        parse_ac_bins(self.ac_bins)

    @property
    def n_out(self) -> int:
        """Output units: ac_dim (continuous) or ac_dim * K logits (binned)."""
        return self.ac_dim if self.ac_bins is None else self.ac_dim * self.ac_bins


def num_params(spec: MLPSpec) -> int:
    """Length of theta: sum over layers of (fan_in + 1) * fan_out."""
    sizes = (spec.ob_dim, *spec.hidden, spec.n_out)
    return sum((a + 1) * b for a, b in pairwise(sizes))


def layout(spec: MLPSpec) -> list[Layer]:
    """The tensors of theta in flat order: l0/w, l0/b, ..., out/w, out/b."""
    sizes = (spec.ob_dim, *spec.hidden, spec.n_out)
    names = [f"l{i}" for i in range(len(spec.hidden))] + ["out"]
    out: list[Layer] = []
    off = 0
    for name, a, b in zip(names, sizes[:-1], sizes[1:], strict=True):
        out.append(Layer(f"{name}/w", (a, b), off))
        off += a * b
        out.append(Layer(f"{name}/b", (b,), off))
        off += b
    return out


@dataclass(frozen=True)
class Params:
    """theta viewed as per-layer (W, b) arrays (views, no copies)."""

    weights: tuple[np.ndarray, ...]
    biases: tuple[np.ndarray, ...]


@dataclass(frozen=True)
class MLP:
    """The policy: ``init`` a theta, ``unflatten`` it once per episode, ``act`` per step."""

    spec: MLPSpec
    _bins: np.ndarray | None = field(init=False, repr=False, compare=False)
    _layers: tuple[Layer, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        k = self.spec.ac_bins
        table = None if k is None else bin_values(self.ac_low, self.ac_high, k)
        object.__setattr__(self, "_bins", table)
        object.__setattr__(self, "_layers", tuple(layout(self.spec)))

    @classmethod
    def for_env(
        cls,
        ob_dim: int,
        ac_low: np.ndarray,
        ac_high: np.ndarray,
        ac_bins: str | int | None = None,
        hidden: tuple[int, ...] = (64, 64),
    ) -> MLP:
        """An MLP for an env's sizes and action bounds (``ac_bins`` as in the reference)."""
        lo = tuple(float(x) for x in np.asarray(ac_low, dtype=np.float64).ravel())
        hi = tuple(float(x) for x in np.asarray(ac_high, dtype=np.float64).ravel())
        return cls(MLPSpec(ob_dim, len(lo), lo, hi, tuple(hidden), parse_ac_bins(ac_bins)))

    @property
    def ac_low(self) -> np.ndarray:
        return np.asarray(self.spec.ac_low, dtype=np.float64)

    @property
    def ac_high(self) -> np.ndarray:
        return np.asarray(self.spec.ac_high, dtype=np.float64)

    @property
    def num_params(self) -> int:
        return num_params(self.spec)

    @property
    def layers(self) -> tuple[Layer, ...]:
        return self._layers

    @property
    def bins(self) -> np.ndarray | None:
        """The (ac_dim, K) float32 table of bin values, or None for continuous actions."""
        return None if self._bins is None else self._bins.copy()

    def init(self, seed: int) -> np.ndarray:
        """A fresh float32 theta: normc weights (1.0 hidden, 0.01 output), zero biases.

        normc (reference ``tf_util.normc_initializer``): standard normal entries, each column
        (one output unit's incoming weights) rescaled to Euclidean norm ``std``. The normals come
        from ``numpy.random.default_rng(seed)``, one ``standard_normal(shape)`` call per weight
        matrix in layout order; the rescaling is done in float64, then rounded to float32.
        """
        rng = np.random.default_rng(seed)
        theta = np.zeros(self.num_params, dtype=np.float32)
        n_w = len(self._layers) // 2
        for i, layer in enumerate(self._layers):
            if not layer.name.endswith("/w"):
                continue  # biases stay zero (reference: tf.zeros_initializer)
            std = OUT_INIT_STD if i // 2 == n_w - 1 else HIDDEN_INIT_STD
            w = rng.standard_normal(layer.shape)
            w *= std / np.sqrt(np.square(w).sum(axis=0, keepdims=True))
            theta[layer.offset : layer.offset + layer.size] = w.astype(np.float32).ravel()
        return theta

    def unflatten(self, theta: np.ndarray) -> Params:
        """Per-layer views of a float32 theta of length ``num_params``."""
        t = np.asarray(theta)
        if t.dtype != np.float32 or t.shape != (self.num_params,):
            raise ValueError(
                f"theta must be float32 of shape ({self.num_params},), got {t.dtype} {t.shape}"
            )
        ws: list[np.ndarray] = []
        bs: list[np.ndarray] = []
        for layer in self._layers:
            view = t[layer.offset : layer.offset + layer.size].reshape(layer.shape)
            (ws if layer.name.endswith("/w") else bs).append(view)
        return Params(tuple(ws), tuple(bs))

    def act(self, params: Params, ob: np.ndarray, norm: ObNorm) -> np.ndarray:
        """The deterministic float32 action for one observation (``(ob_dim,)`` -> ``(ac_dim,)``).

        A batch ``(n, ob_dim)`` gives ``(n, ac_dim)``. Action noise is not added here (the
        episode runner adds it, as the reference's ``MujocoPolicy.act`` does after the net).
        """
        x = np.asarray(ob, dtype=np.float32)
        if x.shape[-1] != self.spec.ob_dim:
            raise ValueError(f"observation has {x.shape[-1]} values, expected {self.spec.ob_dim}")
        x = np.clip((x - norm.mean) / norm.std, -OB_CLIP, OB_CLIP)
        last = len(params.weights) - 1
        for i, (w, b) in enumerate(zip(params.weights, params.biases, strict=True)):
            # sum over the input axis of x_j * W[j, :] in index order j (einsum without
            # optimize: numpy's own loops, no BLAS), then + b, as tf.matmul(x, w) + b
            x = np.einsum("...i,ij->...j", x, w) + b
            if i < last:
                x = np.tanh(x)
        if self._bins is None:
            return x
        k = self.spec.ac_bins
        assert k is not None
        logits = x.reshape(*x.shape[:-1], self.spec.ac_dim, k)
        idx = logits.argmax(axis=-1)  # first maximum on ties, as tf.argmax
        return self._bins[np.arange(self.spec.ac_dim), idx]
