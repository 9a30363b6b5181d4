"""The ES core: OpenAI-ES as in Salimans et al. 2017, as an ask/tell pair over explicit state.

numpy only; it knows nothing of Atari. A parameter vector is a flat float32 array, a member's
perturbation is a slice of the shared noise table named by one integer, and a generation is

    indices = ask(params, generation, noise_size, dim)  # n slice starts, one per antithetic pair
    ... evaluate theta + sigma*eps_i and theta - sigma*eps_i for each i (elsewhere) ...
    state, info = tell(state, params, noise, indices, returns)   # returns: (n, 2) floats

`ask` needs no parameters, only the generation: the driver of Algorithm 2 calls it and sends
the indices out with the tasks. Every replica holds its own `ESState` and runs the same `tell`
on the same indices and returns, so the replicas stay identical by construction; `tell` uses
only element-wise float32 arithmetic in a fixed order (no BLAS reductions), so its result does
not depend on the CPU's vector width either.

Where this departs from the paper's Algorithm 1 (theta += alpha / (n sigma) sum F_i eps_i),
following the reference implementation (openai/evolution-strategies-starter, es_distributed):
  * fitness shaping: F_i is replaced by the centered rank of the return among all 2n returns,
    in [-0.5, 0.5], which makes the update invariant to the scale and outliers of game scores;
  * mirrored sampling: member pairs share eps_i with opposite signs, so a pair contributes
    (rank+_i - rank-_i) * eps_i;
  * divisor 2n: the sum is divided by the number of returns, 2n (Algorithm 1's s, counting both
    members of a pair);
  * no 1/sigma: the gradient is fed to Adam, whose step is invariant to a constant rescaling of
    the gradient (up to its epsilon), so the reference drops the factor; with sigma fixed it only
    rescales the gradient;
  * Adam on -g + l2 * theta: Adam minimises, so the ascent direction is negated, and L2 weight
    decay is added to it before Adam (not to the step).

`update="ars"` replaces the last three with Augmented Random Search's update (Mania, Guy and
Recht 2018, "Simple random search provides a competitive approach to reinforcement learning",
Algorithm 1, V2-t), a departure from the paper offered for Humanoid on few cores: keep the b
pairs whose better member scored highest, and step theta += lr / (b * sigma_R) * sum_i
(F+_i - F-_i) eps_i with the raw returns and sigma_R their standard deviation over the 2b kept
returns (modestyachts/ARS, code/ars.py `aggregate_rollouts`); no ranks, no Adam. The noise, the
antithetic pairs and the scalars-only exchange of Algorithm 2 are unchanged.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from es_atari.core.streams import Stream, generator

RANK_TIES = ("average", "ordinal")
UPDATES = ("openai", "ars")  # the paper's (reference code's) update, or ARS's V2-t
EPISODE_CAP_MODES = ("fixed", "adaptive")


class NoiseSource(Protocol):
    def get(self, index: int, dim: int) -> np.ndarray: ...


@dataclass(frozen=True)
class ESParams:
    population: int  # episodes per generation: 2n, n antithetic pairs
    sigma: float  # noise standard deviation
    learning_rate: float  # Adam step size
    beta1: float
    beta2: float
    adam_epsilon: float
    l2: float  # weight decay coefficient
    rank_ties: str  # "average" (tied returns share their mean rank) or "ordinal" (argsort)
    seed: int  # seeds the noise indices of every generation
    update: str = "openai"  # "openai" (ranks and Adam) or "ars" (top-b pairs, scaled step)
    top_directions: int | None = None  # ars: pairs kept (b); None keeps every pair
    gradient_block: int = 1 << 16  # dim values per block of the weighted sum (cache-sized)
    draw: float = 1.0  # the pairs asked, as a multiple of the population's (first_to_finish)

    @property
    def pairs(self) -> int:
        return self.population // 2

    @property
    def drawn_pairs(self) -> int:
        """The pairs `ask` draws: the population's, or more for a first_to_finish batch (the
        first `pairs` of them are the same either way: one stream, drawn in order)."""
        return max(self.pairs, int(self.pairs * self.draw))


@dataclass(frozen=True)
class AdamState:
    m: np.ndarray  # float32 first moment
    v: np.ndarray  # float32 second moment
    t: int  # number of updates taken


@dataclass(frozen=True)
class ESState:
    theta: np.ndarray  # float32 parameters
    adam: AdamState
    generation: int  # generations completed


@dataclass(frozen=True)
class TellInfo:
    theta_sha256: str
    theta_norm: float
    update_norm: float
    gradient_norm: float


def init_state(theta: np.ndarray) -> ESState:
    theta = np.ascontiguousarray(theta, dtype=np.float32).copy()
    zeros = np.zeros_like(theta)
    return ESState(theta, AdamState(zeros, zeros.copy(), 0), 0)


def ask(params: ESParams, generation: int, noise_size: int, dim: int) -> np.ndarray:
    """This generation's n noise-table slice starts: a function of (seed, generation) only."""
    rng = generator(params.seed, Stream.NOISE_INDICES, generation)
    return rng.integers(0, noise_size - dim + 1, size=params.drawn_pairs, dtype=np.int64)


def perturb(
    theta: np.ndarray, noise: NoiseSource, index: int, sign: int, sigma: float
) -> np.ndarray:
    """theta + sign * sigma * eps, eps = noise[index : index + dim], in float32."""
    eps = noise.get(index, theta.size)
    return theta + np.float32(sign * sigma) * eps


def centered_ranks(x: np.ndarray, ties: str = "average") -> np.ndarray:
    """Ranks of x over all its entries, scaled to [-0.5, 0.5]: rank / (N - 1) - 0.5.

    "ordinal" is the reference code's argsort ranking, which breaks ties by position; "average"
    gives tied entries their mean rank (scipy's rankdata(method="average")), so that identical
    returns, common early in Pong, get identical weights.
    """
    flat = np.asarray(x, dtype=np.float64).ravel()
    n = flat.size
    if n < 2:
        raise ValueError("centered ranks need at least two returns")
    if ties == "ordinal":
        ranks = np.empty(n, dtype=np.float64)
        ranks[flat.argsort(kind="stable")] = np.arange(n, dtype=np.float64)
    elif ties == "average":
        from scipy.stats import rankdata

        ranks = rankdata(flat, method="average") - 1.0
    else:
        raise ValueError(f"rank_ties={ties!r}; valid: {', '.join(RANK_TIES)}")
    return (ranks / (n - 1) - 0.5).reshape(np.shape(x))


def weighted_noise_sum(
    weights: np.ndarray,
    indices: np.ndarray,
    noise: NoiseSource,
    dim: int,
    block: int,
    lo: int = 0,
    hi: int | None = None,
) -> np.ndarray:
    """Entries lo..hi-1 (default: all dim) of sum_i weights[i] * noise[indices[i] : indices[i] +
    dim], in float32, without copying slices.

    The sum runs block by block over the dimension so the accumulator stays in cache, and over
    members in index order inside a block, so every element sees the same operations in the same
    order whatever the block size or the range: the result is bit-identical across replicas and
    CPUs, and a range of it is that range of the whole (es_atari/core/shared_gradient.py).
    """
    hi = dim if hi is None else hi
    weights32 = np.asarray(weights, dtype=np.float32)
    total = np.zeros(hi - lo, dtype=np.float32)
    scratch = np.empty(min(block, hi - lo), dtype=np.float32)
    for start in range(lo, hi, block):
        stop = min(start + block, hi)
        acc, tmp = total[start - lo : stop - lo], scratch[: stop - start]
        for w, index in zip(weights32, indices, strict=True):
            np.multiply(noise.get(int(index) + start, stop - start), w, out=tmp)
            np.add(acc, tmp, out=acc)
    return total


def estimate_gradient(
    returns: np.ndarray,
    indices: np.ndarray,
    noise: NoiseSource,
    dim: int,
    params: ESParams,
    lo: int = 0,
    hi: int | None = None,
) -> np.ndarray:
    """The ascent direction; only its entries lo..hi-1 when a range is given.

    "openai": g = sum_i (rank+_i - rank-_i) eps_i / (2n), the reference code's.
    "ars": g = sum_{i kept} (F+_i - F-_i) eps_i / (b sigma_R), ARS's step direction (module
    docstring); the kept pairs are summed in member order, as every pair is for "openai".
    """
    returns = np.asarray(returns, dtype=np.float64)
    if returns.shape != (indices.size, 2):
        raise ValueError(f"returns must have shape ({indices.size}, 2), got {returns.shape}")
    if params.update == "ars":
        kept = ars_kept_pairs(returns, params.top_directions)
        weights = ars_weights(returns[kept])
        return weighted_noise_sum(weights, indices[kept], noise, dim, params.gradient_block, lo, hi)
    ranks = centered_ranks(returns, params.rank_ties)
    weights = ranks[:, 0] - ranks[:, 1]
    g = weighted_noise_sum(weights, indices, noise, dim, params.gradient_block, lo, hi)
    g /= np.float32(returns.size)
    return g


def ars_kept_pairs(returns: np.ndarray, top: int | None) -> np.ndarray:
    """The member-order positions of the `top` pairs with the highest max(F+, F-) (ARS's
    top-b directions); ties go to the earlier pair, so the choice is a function of the returns."""
    n = returns.shape[0]
    if top is None or top >= n:
        return np.arange(n)
    best = np.max(returns, axis=1)
    order = np.argsort(-best, kind="stable")
    return np.sort(order[:top])


def ars_weights(kept: np.ndarray) -> np.ndarray:
    """(F+_i - F-_i) / (b * sigma_R) for the kept pairs' (b, 2) returns; all zero when the kept
    returns are all equal (ARS would divide by zero: no direction is better than another)."""
    std = float(np.std(kept))
    if std == 0.0:
        return np.zeros(kept.shape[0])
    return (kept[:, 0] - kept[:, 1]) / (kept.shape[0] * std)


def adam_step(adam: AdamState, grad: np.ndarray, params: ESParams) -> tuple[np.ndarray, AdamState]:
    """One step of the reference code's Adam (es_distributed/optimizers.py), minimising `grad`.

    Bias correction is folded into the step size, a = lr * sqrt(1 - b2^t) / (1 - b1^t), and
    epsilon is added to sqrt(v) before that scaling, exactly as the reference does.
    """
    t = adam.t + 1
    b1, b2 = params.beta1, params.beta2
    a = params.learning_rate * math.sqrt(1.0 - b2**t) / (1.0 - b1**t)
    m = np.float32(b1) * adam.m + np.float32(1.0 - b1) * grad
    v = np.float32(b2) * adam.v + np.float32(1.0 - b2) * (grad * grad)
    step = np.float32(-a) * m / (np.sqrt(v) + np.float32(params.adam_epsilon))
    return step.astype(np.float32, copy=False), AdamState(m, v, t)


def tell(
    state: ESState,
    params: ESParams,
    noise: NoiseSource,
    indices: np.ndarray,
    returns: np.ndarray,
    gradient: np.ndarray | None = None,
) -> tuple[ESState, TellInfo]:
    """Apply one generation's update from its returns ((n, 2): [+eps, -eps] per pair);
    `gradient`, if given, is estimate_gradient's result for them, computed elsewhere."""
    theta = state.theta
    g = (
        estimate_gradient(returns, indices, noise, theta.size, params)
        if gradient is None
        else gradient
    )
    if params.update == "ars":  # plain ascent, no Adam: the moments stay as they were
        step = np.float32(params.learning_rate) * (g - np.float32(params.l2) * theta)
        adam = state.adam
    else:
        step, adam = adam_step(state.adam, -g + np.float32(params.l2) * theta, params)
    new_theta = theta + step
    new_state = replace(state, theta=new_theta, adam=adam, generation=state.generation + 1)
    info = TellInfo(
        theta_sha256=sha256_of(new_theta),
        theta_norm=_norm(new_theta),
        update_norm=_norm(step),
        gradient_norm=_norm(g),
    )
    return new_state, info


def sha256_of(theta: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(theta, dtype=np.float32).tobytes()).hexdigest()


def _norm(x: np.ndarray) -> float:
    x64 = x.astype(np.float64)
    return float(np.sqrt(np.dot(x64, x64)))


@dataclass(frozen=True)
class EpisodeCapParams:
    mode: str  # "fixed" or "adaptive"
    initial: int  # agent steps
    ratio: float  # adaptive: cap = ratio * mean episode length of the last generation
    minimum: int
    maximum: int


def next_episode_cap(cap: int, lengths: np.ndarray, params: EpisodeCapParams) -> int:
    """The episode cap (agent steps) for the next generation.

    "fixed" keeps it; "adaptive" is the paper's rule, m = ratio * mean episode length (ratio 2 in
    the paper), bounded to [minimum, maximum]; it depends only on logged lengths, so every
    replica and a resumed run compute the same cap.
    """
    if params.mode == "fixed":
        return cap
    if params.mode != "adaptive":
        raise ValueError(f"episode_cap.mode={params.mode!r}; valid: {', '.join(EPISODE_CAP_MODES)}")
    proposed = math.ceil(params.ratio * float(np.mean(lengths)))
    return int(min(max(proposed, params.minimum), params.maximum))
