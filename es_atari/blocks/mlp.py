"""The MLP policy of the paper's MuJoCo experiments, on a flat float32 theta (numpy; numba loops
forward), for any kind that plays one.

Paper §4.1 (arXiv:1703.03864): a multilayer perceptron with two hidden layers of 64 tanh units;
actions discretised into 10 bins per component for Hopper and Swimmer, continuous elsewhere; no
virtual batch normalisation for MuJoCo. The details follow the reference
code, openai/evolution-strategies-starter, ``es_distributed/policies.py`` (``MujocoPolicy``,
``bins``) and ``es_distributed/tf_util.py`` (``dense``, ``normc_initializer``):

* input ``clip((obs - ob_mean) / ob_std, -5, 5)``, the running statistics of
  ``es_atari.blocks.obstat``;
* hidden layers ``tanh(x @ W + b)``; weights normc-initialised with scale 1.0, biases zero;
* continuous actions: a linear output layer (normc scale 0.01), nothing squashes or clips it;
* ``uniform:K`` actions: the output layer gives ``ac_dim * K`` logits (normc 0.01), read as
  ``(ac_dim, K)``; each dimension takes the argmax bin, and bin ``j`` of dimension ``a`` is the
  value ``low[a] + j / (K - 1) * (high[a] - low[a])``: K evenly spaced values with both action
  bounds among them.

Flat layout (the reference's trainable-variable order, each matrix row-major, i.e. ``[in, out]``
as ``tf_util.dense`` creates it): ``l0/w, l0/b, l1/w, l1/b, ..., out/w, out/b``.

Determinism: ``init`` draws from ``numpy.random.default_rng(seed)`` in layout order, so a seed
gives the same theta on every machine. The forward avoids BLAS and numpy's vectorised sums: it
is numba loops (``_affine``) that add each output unit k's float32 products ``x_j * W[j, k]`` in
index order j, without fast-math (so no fused multiply-add), as tests/test_mujoco.py checks
against a scalar float32 loop; so it does not depend on thread counts, BLAS kernels or SIMD
width. (``numpy.einsum``, used before 2026-12-17, does not keep that order for a layer with one
output, InvertedPendulum's and InvertedDoublePendulum's last: it sums in SIMD partial sums.)
``tanh`` is numpy's, which may dispatch to a different SIMD implementation on another CPU and
differ there at the ulp level, so cross-machine comparisons should allow an ulp. Buffers are
allocated once per episode (``Forward``): per step, the forward costs a quarter of what numpy's
per-call overhead made it (about 10 us against 40 on a slow core, a tenth of a Hopper step).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import pairwise

import numpy as np
from numba import njit

from es_atari.blocks.obstat import ObNorm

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

    def forward(self, params: Params, norm: ObNorm) -> Forward:
        """``act`` for one episode's parameters and normalisation, one observation a call,
        with its buffers allocated once (``Forward``): what an episode's steps call."""
        return Forward(self, params, norm)

    def act(self, params: Params, ob: np.ndarray, norm: ObNorm) -> np.ndarray:
        """The deterministic float32 action for one observation (``(ob_dim,)`` -> ``(ac_dim,)``).

        A batch ``(n, ob_dim)`` gives ``(n, ac_dim)``, row by row. Action noise is not added
        here (the episode runner adds it, as the reference's ``MujocoPolicy.act`` does after
        the net).
        """
        x = np.asarray(ob)
        if x.shape[-1] != self.spec.ob_dim:
            raise ValueError(f"observation has {x.shape[-1]} values, expected {self.spec.ob_dim}")
        forward = self.forward(params, norm)
        if x.ndim == 1:
            return forward(x)
        rows = [forward(row) for row in x.reshape(-1, self.spec.ob_dim)]
        return np.stack(rows).reshape(*x.shape[:-1], self.spec.ac_dim)


@njit(cache=True, nogil=True)
def _normalise(ob: np.ndarray, mean: np.ndarray, std: np.ndarray, out: np.ndarray) -> None:
    """out = clip((float32(ob) - mean) / std, -OB_CLIP, OB_CLIP), element by element."""
    clip = np.float32(OB_CLIP)
    for i in range(out.size):
        v = (np.float32(ob[i]) - mean[i]) / std[i]
        out[i] = v if v != v else min(max(v, -clip), clip)  # NaN stays NaN, as in np.clip


@njit(cache=True, nogil=True)
def _affine(x: np.ndarray, w: np.ndarray, b: np.ndarray, out: np.ndarray) -> None:
    """out = x @ w + b, each output's products added in input order j, as einsum does."""
    n_in, n_out = w.shape
    for k in range(n_out):
        out[k] = 0.0
    for j in range(n_in):
        xj = x[j]
        for k in range(n_out):
            out[k] = out[k] + xj * w[j, k]
    for k in range(n_out):
        out[k] = out[k] + b[k]


@njit(cache=True, nogil=True)
def _binned(logits: np.ndarray, bins: np.ndarray, out: np.ndarray) -> None:
    """Per action dimension the value of its argmax bin (the first maximum, or the first NaN, as
    numpy.argmax)."""
    ac_dim, k = bins.shape
    for a in range(ac_dim):
        best = 0
        for j in range(k):
            v = logits[a * k + j]
            if v != v:  # NaN: numpy's argmax stops at the first one
                best = j
                break
            if v > logits[a * k + best]:
                best = j
        out[a] = bins[a, best]


@njit(cache=True, nogil=True)
def _linear64(
    ob: np.ndarray,
    mean: np.ndarray,
    std: np.ndarray,
    w: np.ndarray,
    b: np.ndarray,
    x: np.ndarray,
    out: np.ndarray,
) -> np.ndarray:
    """A linear policy's continuous action as float64: ``_normalise`` then ``_affine``, the
    same float32 operations in the same order, in one call; the float32 result widened."""
    _normalise(ob, mean, std, x)
    _affine(x, w, b, out)
    return out.astype(np.float64)


class Forward:
    """``MLP.act`` for one observation at a time, with one episode's parameters and
    normalisation, in preallocated buffers."""

    def __init__(self, mlp: MLP, params: Params, norm: ObNorm) -> None:
        mean, std = np.asarray(norm.mean), np.asarray(norm.std)
        if mean.dtype != np.float32 or std.dtype != np.float32:
            raise ValueError(f"the normalisation must be float32, got {mean.dtype} {std.dtype}")
        self._mean, self._std = mean, std
        self._weights, self._biases = params.weights, params.biases
        self._x = np.empty(mlp.spec.ob_dim, np.float32)
        self._layers = tuple(np.empty(w.shape[1], np.float32) for w in params.weights)
        self._bins = mlp.bins
        self._action = np.empty(mlp.spec.ac_dim, np.float32)
        self._linear = len(params.weights) == 1 and self._bins is None

    def float64(self, ob: np.ndarray) -> np.ndarray:
        """``self(ob).astype(np.float64)``, the action an env takes; a linear policy's in one
        compiled call."""
        if not self._linear or ob.shape != self._x.shape:
            return self(ob).astype(np.float64)
        return _linear64(
            ob, self._mean, self._std, self._weights[0], self._biases[0], self._x, self._layers[0]
        )

    def __call__(self, ob: np.ndarray) -> np.ndarray:
        """The action for one ``(ob_dim,)`` observation; a new array each call."""
        if ob.shape != self._x.shape:
            raise ValueError(f"observation has shape {ob.shape}, expected {self._x.shape}")
        _normalise(ob, self._mean, self._std, self._x)
        x, last = self._x, len(self._layers) - 1
        for i, out in enumerate(self._layers):
            _affine(x, self._weights[i], self._biases[i], out)
            if i < last:
                np.tanh(out, out=out)
            x = out
        if self._bins is None:
            return x.copy()
        _binned(x, self._bins, self._action)
        return self._action.copy()
