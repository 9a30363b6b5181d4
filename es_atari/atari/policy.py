"""The paper's Atari policy: the A3C FF network of Mnih et al. 2016 with virtual batch norm.

    obs (4 x 84 x 84 uint8, scaled to [0, 1])
    -> conv 16 filters 8x8 stride 4 -> VBN -> ReLU
    -> conv 32 filters 4x4 stride 2 -> VBN -> ReLU
    -> fully connected 256          -> VBN -> ReLU
    -> linear, one logit per action -> argmax (greedy, deterministic)

Virtual batch norm (Salimans et al. 2016, "Improved techniques for training GANs", §3.4; the
paper, §2.2): for each parameter vector, a fixed
reference batch of 128 observations (random play, collected once per run) is passed through the
network; each VBN layer normalises with that batch's per-channel (conv) or per-unit (fc) mean and
biased variance, then applies its learned scale and shift. The statistics depend on theta and on
the reference batch only, never on the observation being acted on, and are fixed for the episode.

Padding is TensorFlow's "SAME" (the reference code's): 84 -> 21 -> 11, so the fc layer sees
32*11*11 = 3872 inputs. Convolutions carry no bias: VBN subtracts the per-channel mean right
after them, which cancels any bias exactly, so a bias would only add noise dimensions that change
nothing. Parameters: 4,096 (conv1) + 8,192 (conv2) + 991,232 (fc) + 608 (VBN scales and
shifts: 2 x (16 + 32 + 256)) + 257 A (output weights and bias) = 1,004,128 + 257 A: 1,005,670 for
Pong (A = 6), 1,008,754 for 18 actions, the "about 1.0M" of the reference code. With "valid"
padding (PyTorch's default; 84 -> 20 -> 9) it is 676,448 + 257 A (about 0.68M).

Theta is one flat float32 vector; `layout` names its slices. The per-step forward uses weights
folded with the frozen VBN statistics (and the /255 input scaling), so normalisation costs nothing
per step; `logits` is the unfolded definition, kept for the tests that check the folding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

PADDINGS = ("same", "valid")
FORWARDS = ("numba", "torch")


@dataclass(frozen=True)
class ParamSpec:
    name: str
    shape: tuple[int, ...]
    init: str  # "glorot" | "ones" | "zeros"
    fan_in: int = 0
    fan_out: int = 0

    @property
    def size(self) -> int:
        return math.prod(self.shape)


def _out_size(size: int, kernel: int, stride: int, padding: str) -> int:
    if padding == "same":
        return math.ceil(size / stride)
    return (size - kernel) // stride + 1


def _same_pad(size: int, kernel: int, stride: int) -> tuple[int, int]:
    """TF "SAME" padding for one axis: the odd pixel goes after (right / bottom), as in TF."""
    out = math.ceil(size / stride)
    total = max((out - 1) * stride + kernel - size, 0)
    return total // 2, total - total // 2


@dataclass(frozen=True)
class VBNStats:
    """Per-layer (mean, variance) of the reference batch, for one theta."""

    means: tuple[torch.Tensor, torch.Tensor, torch.Tensor]
    variances: tuple[torch.Tensor, torch.Tensor, torch.Tensor]


class AtariPolicy:
    """The network as functions of a flat theta; holds the reference batch, no parameters."""

    CONVS = ((16, 8, 4), (32, 4, 2))  # (filters, kernel, stride)
    HIDDEN = 256

    def __init__(
        self,
        n_actions: int,
        frame_stack: int = 4,
        screen_size: int = 84,
        padding: str = "same",
        vbn_epsilon: float = 1e-3,
    ) -> None:
        if padding not in PADDINGS:
            raise ValueError(f"padding={padding!r}; valid: {', '.join(PADDINGS)}")
        self.n_actions = n_actions
        self.padding = padding
        self.vbn_epsilon = vbn_epsilon
        self.obs_shape = (frame_stack, screen_size, screen_size)

        specs: list[ParamSpec] = []
        self._pads: list[tuple[int, int, int, int]] = []
        channels, size = frame_stack, screen_size
        for i, (filters, kernel, stride) in enumerate(self.CONVS, start=1):
            if padding == "same":
                before, after = _same_pad(size, kernel, stride)
                self._pads.append((before, after, before, after))
            else:
                self._pads.append((0, 0, 0, 0))
            specs.append(
                ParamSpec(
                    f"conv{i}.weight",
                    (filters, channels, kernel, kernel),
                    "glorot",
                    channels * kernel * kernel,
                    filters * kernel * kernel,
                )
            )
            specs += [ParamSpec(f"vbn{i}.gamma", (filters,), "ones")]
            specs += [ParamSpec(f"vbn{i}.beta", (filters,), "zeros")]
            channels, size = filters, _out_size(size, kernel, stride, padding)
        flat = channels * size * size
        h = self.HIDDEN
        specs += [ParamSpec("fc.weight", (h, flat), "glorot", flat, h)]
        specs += [ParamSpec("vbn3.gamma", (h,), "ones"), ParamSpec("vbn3.beta", (h,), "zeros")]
        specs += [ParamSpec("out.weight", (n_actions, h), "glorot", h, n_actions)]
        specs += [ParamSpec("out.bias", (n_actions,), "zeros")]
        self.layout: tuple[ParamSpec, ...] = tuple(specs)
        self.num_params = sum(s.size for s in specs)
        self.reference_batch: np.ndarray | None = None  # as given: checkpoints hold a copy
        self._reference: torch.Tensor | None = None

    # -- parameters ---------------------------------------------------------------------------

    def init_theta(self, seed: int) -> np.ndarray:
        """Initial theta: Glorot-uniform weights (TF's layer default, as in the reference code),
        VBN scales 1, shifts and the output bias 0; drawn with numpy's PCG64 from `seed`, which
        gives the same bits on every platform."""
        rng = np.random.default_rng(seed)
        parts = []
        for spec in self.layout:
            if spec.init == "glorot":
                limit = math.sqrt(6.0 / (spec.fan_in + spec.fan_out))
                parts.append(rng.uniform(-limit, limit, spec.size).astype(np.float32))
            elif spec.init == "ones":
                parts.append(np.ones(spec.size, np.float32))
            else:
                parts.append(np.zeros(spec.size, np.float32))
        return np.concatenate(parts)

    def unflatten(self, theta: np.ndarray) -> dict[str, torch.Tensor]:
        """Views of theta as named tensors (no copy)."""
        theta = np.asarray(theta)
        if theta.dtype != np.float32 or theta.shape != (self.num_params,):
            raise ValueError(
                f"theta must be float32 of shape ({self.num_params},), "
                f"got {theta.dtype} {theta.shape}"
            )
        flat = torch.from_numpy(np.ascontiguousarray(theta))
        out, offset = {}, 0
        for spec in self.layout:
            out[spec.name] = flat[offset : offset + spec.size].view(spec.shape)
            offset += spec.size
        return out

    # -- virtual batch norm -------------------------------------------------------------------

    def set_reference_batch(self, observations: np.ndarray) -> None:
        """The fixed VBN reference batch: (B, 4, 84, 84) uint8 observations from random play."""
        if observations.dtype != np.uint8 or observations.shape[1:] != self.obs_shape:
            raise ValueError(f"reference batch must be uint8 (B, {self.obs_shape}) observations")
        self.reference_batch = observations
        # Scaled and padded once: every episode passes this batch through the network.
        self._reference = F.pad(torch.from_numpy(observations).float() / 255.0, self._pads[0])

    def vbn_stats(self, theta: np.ndarray) -> VBNStats:
        """The reference batch's statistics at each VBN layer under this theta."""
        if self._reference is None:
            raise RuntimeError("set_reference_batch must be called before vbn_stats")
        w = self.unflatten(theta)
        means, variances = [], []
        with torch.inference_mode():
            x = self._reference
            for i in (1, 2, 3):
                if i == 1:
                    x = F.conv2d(x, w["conv1.weight"], stride=self.CONVS[0][2])
                else:
                    x = self._linear_part(i, x, w)
                # Two passes (mean, then the mean square of the centred values, which are
                # also the next layer's input): several times faster on CPU than
                # torch.var_mean's strided reduction over (batch, height, width).
                dims = (0, 2, 3) if x.dim() == 4 else (0,)
                mean = x.mean(dim=dims, keepdim=True)
                centred = x - mean
                var = (centred * centred).mean(dim=dims)
                means.append(mean.flatten())
                variances.append(var)
                if i < 3:  # the last layer's normalised output is not needed
                    shape = (1, -1, 1, 1) if x.dim() == 4 else (1, -1)
                    scale = w[f"vbn{i}.gamma"] / torch.sqrt(var + self.vbn_epsilon)
                    x = centred.mul_(scale.view(shape)).add_(w[f"vbn{i}.beta"].view(shape))
                    x = x.relu_()
        # [arg-type]: three layers, so three of each; mypy sees tuple[Tensor, ...]
        return VBNStats(tuple(means), tuple(variances))  # type: ignore[arg-type]

    def logits(self, theta: np.ndarray, observations: np.ndarray, stats: VBNStats) -> np.ndarray:
        """The unfolded network: (B, 4, 84, 84) uint8 -> (B, A) float32 logits."""
        w = self.unflatten(theta)
        with torch.inference_mode():
            x = torch.from_numpy(np.ascontiguousarray(observations)).float() / 255.0
            for i in (1, 2, 3):
                x = self._linear_part(i, x, w)
                gamma, beta = w[f"vbn{i}.gamma"], w[f"vbn{i}.beta"]
                mean, var = stats.means[i - 1], stats.variances[i - 1]
                x = F.relu(self._normalise(x, mean, var, gamma, beta))
            return F.linear(x, w["out.weight"], w["out.bias"]).numpy()

    def _linear_part(self, layer: int, x: torch.Tensor, w: dict[str, torch.Tensor]) -> torch.Tensor:
        if layer == 3:
            return F.linear(x.flatten(1), w["fc.weight"])
        stride = self.CONVS[layer - 1][2]
        return F.conv2d(F.pad(x, self._pads[layer - 1]), w[f"conv{layer}.weight"], stride=stride)

    def _normalise(self, x, mean, var, gamma, beta) -> torch.Tensor:
        shape = (1, -1, 1, 1) if x.dim() == 4 else (1, -1)
        scale = gamma / torch.sqrt(var + self.vbn_epsilon)
        return (x - mean.view(shape)) * scale.view(shape) + beta.view(shape)

    # -- the per-episode policy ---------------------------------------------------------------

    def freeze(
        self, theta: np.ndarray, forward: str = "numba", refresh_every: int = 100
    ) -> FrozenPolicy | TorchFrozenPolicy:
        """The policy for one episode: VBN statistics computed once and folded into the weights.

        Per layer, BN(Wx) = (Wx - mean) * s + beta with s = gamma / sqrt(var + eps) equals
        (W * s) x + (beta - mean * s): one convolution with a bias, no normalisation per step.
        The first layer's weights also absorb the 1/255 input scaling, so the uint8 frames are
        only converted to float.
        """
        stats = self.vbn_stats(theta)
        w = self.unflatten(theta)
        folded: list[tuple[torch.Tensor, torch.Tensor]] = []
        with torch.inference_mode():
            for i, name in enumerate(("conv1.weight", "conv2.weight", "fc.weight")):
                gamma, beta = w[f"vbn{i + 1}.gamma"], w[f"vbn{i + 1}.beta"]
                scale = gamma / torch.sqrt(stats.variances[i] + self.vbn_epsilon)
                shape = (-1,) + (1,) * (w[name].dim() - 1)
                weight = w[name] * scale.view(shape)
                if i == 0:
                    weight = weight / 255.0
                folded.append((weight.contiguous(), (beta - stats.means[i] * scale).contiguous()))
            folded.append((w["out.weight"].clone(), w["out.bias"].clone()))
        strides = tuple(s for _, _, s in self.CONVS)
        if forward == "torch":
            return TorchFrozenPolicy(folded, self._pads, strides)
        if forward != "numba":
            raise ValueError(f"forward={forward!r}; valid: {', '.join(FORWARDS)}")
        return FrozenPolicy(folded, self._pads, strides, self.obs_shape, refresh_every)


class TorchFrozenPolicy:
    """Greedy actions from folded weights with torch at batch 1 (kept as the benchmark's
    baseline for the numba kernel, and for batched logits)."""

    def __init__(self, layers, pads, strides) -> None:
        (self._w1, self._b1), (self._w2, self._b2), (self._w3, self._b3), (self._wo, self._bo) = (
            layers
        )
        self._pads = pads
        self._strides = strides

    def logits(self, observations: np.ndarray) -> np.ndarray:
        """(B, 4, 84, 84) uint8 -> (B, A) float32."""
        with torch.inference_mode():
            return self._forward(torch.from_numpy(np.ascontiguousarray(observations))).numpy()

    def act(self, observation: np.ndarray) -> int:
        """The greedy action for one (4, 84, 84) uint8 observation (ties: the lowest index)."""
        with torch.inference_mode():
            x = torch.from_numpy(observation).unsqueeze(0)
            return int(self._forward(x).argmax(dim=1).item())

    def _forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x.float()
        x = F.relu(F.conv2d(F.pad(x, self._pads[0]), self._w1, self._b1, stride=self._strides[0]))
        x = F.relu(F.conv2d(F.pad(x, self._pads[1]), self._w2, self._b2, stride=self._strides[1]))
        x = F.relu(F.linear(x.flatten(1), self._w3, self._b3))
        return F.linear(x, self._wo, self._bo)


class FrozenPolicy:
    """Greedy actions from folded weights through the incremental numba forward
    (es_atari/atari/kernels.py).

    Stateful within an episode: a step whose stack is the previous one shifted by one new frame
    is evaluated incrementally from what changed; any other observation (the first of an
    episode, or an unrelated one) and every `refresh_every`-th step is evaluated densely. The
    stack check is an exact comparison of frames, so actions never depend on stale state.
    """

    def __init__(self, layers, pads, strides, obs_shape, refresh_every: int = 100) -> None:
        from es_atari.atari import kernels

        self._kernels = kernels
        (w1, b1), (w2, b2), (w3, b3), (wo, bo) = layers
        f1, positions, k1, _ = w1.shape
        f2, _, k2, _ = w2.shape
        _, size, _ = obs_shape
        (p1, q1), (p2, q2) = pads[0][:2], pads[1][:2]
        s1 = (size + p1 + q1 - k1) // strides[0] + 1
        s2 = (s1 + p2 + q2 - k2) // strides[1] + 1
        hidden = w3.shape[0]
        contiguous = np.ascontiguousarray
        self._refresh_every = refresh_every
        pixels = size * size
        self._weights = kernels.Weights(
            pad1=p1,
            stride1=strides[0],
            w1s=contiguous(w1.permute(1, 2, 3, 0).numpy()),
            w1m=contiguous(w1.reshape(f1, -1).numpy()),
            b1=b1.numpy(),
            pad2=p2,
            stride2=strides[1],
            w2s=contiguous(w2.permute(1, 2, 3, 0).numpy()),
            w2m=contiguous(w2.reshape(f2, -1).numpy()),
            b2=b2.numpy(),
            # fc rows in HWC order: row (y, x, c) is torch's flattened input c*S2*S2 + y*S2 + x
            w3t=contiguous(
                w3.view(hidden, f2, s2, s2).permute(2, 3, 1, 0).reshape(-1, hidden).numpy()
            ),
            b3=b3.numpy(),
            wo=contiguous(wo.numpy()),
            bo=bo.numpy(),
        )
        self._state = kernels.State(
            prev=np.zeros((size, size), np.uint8),
            ys=np.zeros((positions, pixels), np.int64),
            xs=np.zeros((positions, pixels), np.int64),
            ds=np.zeros((positions, pixels), np.float32),
            counts=np.zeros(positions, np.int64),
            z1=np.zeros((s1, s1, f1), np.float32),
            h1=np.zeros((s1 + p2 + q2, s1 + p2 + q2, f1), np.float32),
            z2=np.zeros((s2, s2, f2), np.float32),
            h2=np.zeros(s2 * s2 * f2, np.float32),
            z3=np.zeros(hidden, np.float32),
            logits=np.empty(wo.shape[0], np.float32),
            padded=np.zeros((positions, size + p1 + q1, size + p1 + q1), np.uint8),
            cols1=np.empty((positions * k1 * k1, s1 * s1), np.float32),
            cols2=np.empty((f1 * k2 * k2, s2 * s2), np.float32),
            out1=np.empty((f1, s1 * s1), np.float32),
            out2=np.empty((f2, s2 * s2), np.float32),
        )
        self._last = np.zeros(obs_shape, np.uint8)
        self._slot = 0
        self._since_refresh = -1  # no state yet

    def act(self, observation: np.ndarray) -> int:
        """The greedy action for one (4, 84, 84) uint8 observation (ties: the lowest index)."""
        k = self._kernels
        shifted = 0 <= self._since_refresh < self._refresh_every - 1 and np.array_equal(
            observation[:-1], self._last[1:]
        )
        self._last[:] = observation
        self._slot = (self._slot + 1) % self._state.counts.size
        if shifted:
            action = k.step(observation[-1], self._slot, self._weights, self._state)
            self._since_refresh += 1
        else:
            action = k.refresh(observation, self._slot, self._weights, self._state)
            self._since_refresh = 0
        return int(action)

    def logits(self, observations: np.ndarray) -> np.ndarray:
        """(B, 4, 84, 84) uint8 -> (B, A) float32, one observation at a time, in order."""
        out = np.empty((len(observations), self._state.logits.size), np.float32)
        for i, obs in enumerate(observations):
            self.act(obs)
            out[i] = self._state.logits
        return out
