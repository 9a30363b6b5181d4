"""The per-step forward of the folded A3C FF network: an incremental (delta) evaluation in numba.

Why: at batch 1, torch spends longer per agent step on this network than the emulator spends
on the 4 frames the step decides; the fully connected layer alone reads 4 MB of weights per
step. But consecutive Atari frames differ in few pixels, so most of each layer's input is what
it was a step before (docs/performance.md has both measurements).

The network is linear up to each ReLU, so every pre-activation can be updated by the change of
its input alone:

  * conv1 (pre-activation z1) is a sum over the 4 stack positions of a convolution of that
    frame. When the stack shifts, position c's frame changes by d_(t-3+c), the difference of two
    consecutive frames; z1 += sum_c conv_c(d_(t-3+c)), scattered from the few changed pixels.
  * h1 = relu(z1 + b1) is recomputed element-wise; wherever it changed, its change is scattered
    into conv2's pre-activation z2 (at most 4 output pixels x 32 filters per changed value).
  * likewise h2 = relu(z2 + b2), and each changed input j adds its change times row j of the
    transposed fc matrix to z3: the layer reads only those rows (8-21% of them).
  * the output layer (256 x A) is evaluated densely.

Increments accumulate float32 rounding, so every `refresh_every` steps (and at every observation
that is not the previous stack shifted by one frame) all pre-activations are recomputed densely
from the frames (im2col + BLAS), which bounds the drift to that of a few hundred additions.
Arithmetic is float32 in a fixed order, without fastmath, so the same observations give the same
logits in every process of a machine. tests/test_policy.py checks actions and logits against the
unfolded torch network on real trajectories; docs/performance.md has the measured speed.

Layouts: activations are height-width-channel, so a pixel's channels are one contiguous vector;
filters are (in, ky, kx, out); the fc matrix is transposed with rows in HWC order.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit


class Weights(NamedTuple):
    """The folded network of one episode (es_atari/atari/policy.py, AtariPolicy.freeze)."""

    pad1: int  # "SAME" padding before conv1's input (top/left)
    stride1: int
    w1s: np.ndarray  # conv1 filters (positions, k, k, F1), for scattering changed pixels
    w1m: np.ndarray  # conv1 as a matrix (F1, positions*k*k), for the dense refresh
    b1: np.ndarray
    pad2: int
    stride2: int
    w2s: np.ndarray  # conv2 filters (F1, k, k, F2)
    w2m: np.ndarray  # conv2 as a matrix (F2, F1*k*k)
    b2: np.ndarray
    w3t: np.ndarray  # fc, transposed, rows in HWC order
    b3: np.ndarray
    wo: np.ndarray  # output layer (A, hidden)
    bo: np.ndarray


class State(NamedTuple):
    """What one episode's forward keeps between steps, and the dense refresh's scratch."""

    prev: np.ndarray  # the newest frame seen (84, 84) uint8
    ys: np.ndarray  # per stack slot: the changed pixels' rows, columns and differences
    xs: np.ndarray
    ds: np.ndarray
    counts: np.ndarray  # per stack slot: how many pixels changed
    z1: np.ndarray  # pre-activations (HWC) and the padded activations after each ReLU
    h1: np.ndarray
    z2: np.ndarray
    h2: np.ndarray
    z3: np.ndarray
    logits: np.ndarray
    padded: np.ndarray  # dense refresh only: the padded stack, im2col columns, products
    cols1: np.ndarray
    cols2: np.ndarray
    out1: np.ndarray
    out2: np.ndarray


@njit(cache=True, nogil=True, boundscheck=False)
def frame_diff(new, prev, ys, xs, ds):
    """Record the pixels where `new` differs from `prev` (then prev := new); return the count."""
    count = 0
    for y in range(new.shape[0]):
        for x in range(new.shape[1]):
            a, b = new[y, x], prev[y, x]
            if a != b:
                ys[count] = y
                xs[count] = x
                ds[count] = np.float32(a) - np.float32(b)
                count += 1
                prev[y, x] = a
    return count


@njit(cache=True, nogil=True, boundscheck=False)
def _scatter_conv1(ys, xs, ds, count, position, pad, stride, w1s, z1):
    kernel, s1, filters = w1s.shape[1], z1.shape[0], z1.shape[2]
    for i in range(count):
        py, px, d = ys[i] + pad, xs[i] + pad, ds[i]
        oy_lo, oy_hi = max(0, (py - kernel + stride) // stride), min(s1 - 1, py // stride)
        ox_lo, ox_hi = max(0, (px - kernel + stride) // stride), min(s1 - 1, px // stride)
        for oy in range(oy_lo, oy_hi + 1):
            ky = py - oy * stride
            for ox in range(ox_lo, ox_hi + 1):
                kx = px - ox * stride
                for f in range(filters):
                    z1[oy, ox, f] += d * w1s[position, ky, kx, f]


# _scatter_conv1 and _update_h1 share their window arithmetic on purpose: a common numba helper
# (even inline="always") made a step twice as slow here.
@njit(cache=True, nogil=True, boundscheck=False)
def _update_h1(z1, b1, h1, pad2, stride2, w2s, z2):
    """h1 = relu(z1 + b1) where it changed, scattering each change into z2."""
    s1, f1 = z1.shape[0], z1.shape[2]
    kernel, s2, f2 = w2s.shape[1], z2.shape[0], z2.shape[2]
    for y in range(s1):
        py = y + pad2
        oy_lo, oy_hi = max(0, (py - kernel + stride2) // stride2), min(s2 - 1, py // stride2)
        for x in range(s1):
            px = x + pad2
            ox_lo, ox_hi = max(0, (px - kernel + stride2) // stride2), min(s2 - 1, px // stride2)
            for c in range(f1):
                new = max(z1[y, x, c] + b1[c], np.float32(0.0))
                old = h1[py, px, c]
                if new != old:
                    h1[py, px, c] = new
                    d = new - old
                    for oy in range(oy_lo, oy_hi + 1):
                        ky = py - oy * stride2
                        for ox in range(ox_lo, ox_hi + 1):
                            kx = px - ox * stride2
                            for f in range(f2):
                                z2[oy, ox, f] += d * w2s[c, ky, kx, f]


@njit(cache=True, nogil=True, boundscheck=False)
def _update_h2(z2, b2, h2, w3t, z3):
    """h2 = relu(z2 + b2) where it changed, adding each change times its fc row into z3."""
    s2, f2, hidden = z2.shape[0], z2.shape[2], z3.shape[0]
    for y in range(s2):
        for x in range(s2):
            for c in range(f2):
                j = (y * s2 + x) * f2 + c
                new = max(z2[y, x, c] + b2[c], np.float32(0.0))
                old = h2[j]
                if new != old:
                    h2[j] = new
                    d = new - old
                    for i in range(hidden):
                        z3[i] += d * w3t[j, i]


@njit(cache=True, nogil=True, boundscheck=False)
def _output(z3, b3, wo, bo, logits):
    best, best_value = 0, np.float32(-np.inf)
    for a in range(wo.shape[0]):
        total = bo[a]
        for i in range(z3.shape[0]):
            x = z3[i] + b3[i]
            if x > 0.0:
                total += x * wo[a, i]
        logits[a] = total
        if total > best_value:
            best, best_value = a, total
    return best


@njit(cache=True, nogil=True, boundscheck=False)
def step(new_frame, slot, w, s):
    """One incremental step: the stack shifted by `new_frame` (weights `w`, state `s`).
    Returns the greedy action."""
    positions = s.counts.shape[0]
    s.counts[slot] = frame_diff(new_frame, s.prev, s.ys[slot], s.xs[slot], s.ds[slot])
    for c in range(positions):
        k = (slot - (positions - 1) + c) % positions  # the diff that moved stack position c
        _scatter_conv1(s.ys[k], s.xs[k], s.ds[k], s.counts[k], c, w.pad1, w.stride1, w.w1s, s.z1)
    _update_h1(s.z1, w.b1, s.h1, w.pad2, w.stride2, w.w2s, s.z2)
    _update_h2(s.z2, w.b2, s.h2, w.w3t, s.z3)
    return _output(s.z3, w.b3, w.wo, w.bo, s.logits)


@njit(cache=True, nogil=True, boundscheck=False)
def refresh(stack, slot, w, s):
    """Recompute every pre-activation densely from the stack, and the frame diffs within it."""
    positions, size = stack.shape[0], stack.shape[1]
    z1, h1, z2, h2, cols1, cols2 = s.z1, s.h1, s.z2, s.h2, s.cols1, s.cols2
    pad1, stride1, pad2, stride2 = w.pad1, w.stride1, w.pad2, w.stride2
    s1, f1 = z1.shape[0], z1.shape[2]
    kernel1 = int(np.sqrt(cols1.shape[0] // positions))
    s.padded[:, pad1 : pad1 + size, pad1 : pad1 + size] = stack
    for c in range(positions):
        for ky in range(kernel1):
            for kx in range(kernel1):
                q = (c * kernel1 + ky) * kernel1 + kx
                for oy in range(s1):
                    iy = oy * stride1 + ky
                    for ox in range(s1):
                        cols1[q, oy * s1 + ox] = s.padded[c, iy, ox * stride1 + kx]
    out1 = s.out1
    np.dot(w.w1m, cols1, out1)
    for f in range(f1):
        for p in range(s1 * s1):
            z1[p // s1, p % s1, f] = out1[f, p]
            h1[pad2 + p // s1, pad2 + p % s1, f] = max(out1[f, p] + w.b1[f], np.float32(0.0))
    s2, f2 = z2.shape[0], z2.shape[2]
    kernel2 = int(np.sqrt(cols2.shape[0] // f1))
    for c in range(f1):
        for ky in range(kernel2):
            for kx in range(kernel2):
                q = (c * kernel2 + ky) * kernel2 + kx
                for oy in range(s2):
                    iy = oy * stride2 + ky
                    for ox in range(s2):
                        cols2[q, oy * s2 + ox] = h1[iy, ox * stride2 + kx, c]
    out2 = s.out2
    np.dot(w.w2m, cols2, out2)
    for f in range(f2):
        for p in range(s2 * s2):
            z2[p // s2, p % s2, f] = out2[f, p]
            h2[p * f2 + f] = max(out2[f, p] + w.b2[f], np.float32(0.0))
    s.z3[:] = np.dot(h2, w.w3t)
    # the diffs that brought the stack's frames in, for the next incremental steps
    prev = s.prev
    for c in range(1, positions):
        k = (slot - (positions - 1) + c) % positions
        prev[:, :] = stack[c - 1]
        s.counts[k] = frame_diff(stack[c], prev, s.ys[k], s.xs[k], s.ds[k])
    prev[:, :] = stack[positions - 1]
    return _output(s.z3, w.b3, w.wo, w.bo, s.logits)
