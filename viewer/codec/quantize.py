"""Quantizers for the K coefficient layers, chosen by name and recorded in the file.

Each quantizer turns (K, H, W, 3) float32 layers (a codec's coefficients or samples) into stored
arrays and back: ``encode(coeffs) -> {"coeffs": stored, ...params}``, ``decode(arrays) ->
float32``, ``error_bound(arrays) -> (K, 3)`` the largest absolute error per layer and channel for
values inside its range (tests check it), and ``gpu_layout(arrays)``: how it lays itself out on
the GPU (the texture layers to upload, their texture dtype, and the per-layer affine map from a
fetched texel to the layer's value; viewer/render/renderer.py uploads it, the shaders apply it).

* ``thesis``: faithful to the thesis (section 4.4, eq. 3.7): coefficient k divided by Q[k] and
  rounded to a signed byte. Q is the 8x8 table the thesis prints, read in zig-zag order:
  52, 55, 63, 62, 59, 61, 66, ... That table is not JPEG's luminance quantization table
  (16 11 10 16 24 40 51 61 / ...) but the example 8x8 *image block* of JPEG tutorials
  (ERRATA 1); we reproduce it anyway. Its steps of ~50-150 are far too coarse for the higher
  coefficients, most of which round to 0. Its DC term clips to int8 above N = 2725 samples
  (:func:`thesis_max_samples`; a white texel at N = 4096 would decode to 231): encoding refuses
  larger N, and ``clipped`` counts what any quantizer would clip.
* ``affine8``: per layer and channel, an offset (the minimum) and a scale ((max - min) / 255)
  chosen from the data; uint8. Error <= scale / 2.
* ``float16``: IEEE half floats. Relative error <= 2^-11.
* ``uint8``: the value itself, rounded to a byte (0..255): for layers that are stored sample codes
  already (the ``nearest`` and ``lerp`` codecs' keyframes), where it is exact.

A change to a quantizer's maths changes the encodings of every codec that uses it: bump those
codecs' versions (viewer/codec/base.py), or caches serve encodings of the old maths.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Callable

import numpy as np

# Eq. 3.7 as printed (the JPEG-tutorial example block, ERRATA 1).
THESIS_TABLE_8X8 = np.array([
    [52, 55, 61, 66, 70, 61, 64, 73],
    [63, 59, 55, 90, 109, 85, 69, 72],
    [62, 59, 68, 113, 144, 104, 66, 73],
    [63, 58, 71, 122, 154, 106, 70, 69],
    [67, 61, 68, 104, 126, 88, 68, 70],
    [79, 65, 60, 70, 77, 68, 58, 75],
    [85, 71, 64, 59, 55, 61, 65, 83],
    [87, 79, 69, 68, 65, 76, 78, 94],
], dtype=np.float32)


def zigzag_order(size: int = 8) -> list[tuple[int, int]]:
    """(row, column) of an size x size block in JPEG zig-zag order."""
    cells = [(r, c) for r in range(size) for c in range(size)]
    # anti-diagonals; odd ones run top-right to bottom-left (row ascending), even ones the reverse
    return sorted(cells, key=lambda rc: (rc[0] + rc[1], rc[0] if (rc[0] + rc[1]) % 2 else -rc[0]))


THESIS_Q = np.array([THESIS_TABLE_8X8[r, c] for r, c in zigzag_order()], dtype=np.float32)


VALUE_LO, VALUE_HI = -128.0, 127.0  # the transform's input: stored samples 0..255 minus 128


def thesis_clip_free(n: int, k: int) -> bool:
    """Whether no signal of N values in [VALUE_LO, VALUE_HI] can give a first-K coefficient that
    clips to int8 after division by the thesis table (exact worst case over the DCT-II basis)."""
    from viewer.codec.dct import weights

    basis = weights(np.arange(n), n, k)  # (N, K): coefficient k = sum over samples of basis * value
    pos, neg = np.maximum(basis, 0.0).sum(axis=0), np.minimum(basis, 0.0).sum(axis=0)
    q = THESIS_Q[:k].astype(np.float64)
    hi = (VALUE_HI * pos + VALUE_LO * neg) / q  # largest coefficient / Q
    lo = (VALUE_LO * pos + VALUE_HI * neg) / q  # smallest
    margin = 1e-3  # for the float32 transform's rounding
    return bool((hi < 127.5 - margin).all() and (lo > -128.5 + margin).all())


@functools.lru_cache(maxsize=None)
def thesis_max_samples(k: int = 1) -> int:
    """The largest N whose first K coefficients never clip to int8 (the DC term binds: about
    (127.5 * 52 / 127)^2 = 2725, from DC = 127 sqrt(N) for a white texel and Q[0] = 52)."""
    lo, hi = max(k, 2), 1 << 16
    if not thesis_clip_free(lo, k):
        return 0
    while hi - lo > 1:  # clip-free is monotone in N: every worst case grows like sqrt(N)
        mid = (lo + hi) // 2
        lo, hi = (mid, hi) if thesis_clip_free(mid, k) else (lo, mid)
    return lo


def _thesis_encode(coeffs):
    k = coeffs.shape[0]
    if k > len(THESIS_Q):
        raise ValueError(f"the thesis quantizer has {len(THESIS_Q)} table entries; K = {k} is too many")
    q = THESIS_Q[:k]
    stored = np.clip(np.rint(coeffs / q[:, None, None, None]), -128, 127).astype(np.int8)
    return {"coeffs": stored, "q_table": q.copy()}


def _thesis_clipped(coeffs) -> int:
    q = THESIS_Q[:coeffs.shape[0]]
    scaled = np.rint(coeffs / q[:, None, None, None])
    return int(np.count_nonzero((scaled < -128) | (scaled > 127)))


def _thesis_decode(arrays):
    q = arrays["q_table"].astype(np.float32)
    return arrays["coeffs"].astype(np.float32) * q[:, None, None, None]


def _thesis_bound(arrays):
    return np.repeat(arrays["q_table"].astype(np.float64)[:, None] / 2, 3, axis=1)


def _affine_encode(coeffs):
    lo = coeffs.min(axis=(1, 2)).astype(np.float32)  # (K, 3)
    hi = coeffs.max(axis=(1, 2)).astype(np.float32)
    scale = np.where(hi > lo, (hi - lo) / 255.0, 1.0).astype(np.float32)
    stored = np.clip(np.rint((coeffs - lo[:, None, None, :]) / scale[:, None, None, :]), 0, 255).astype(np.uint8)
    return {"coeffs": stored, "scale": scale, "offset": lo}


def _affine_decode(arrays):
    scale, offset = arrays["scale"].astype(np.float32), arrays["offset"].astype(np.float32)
    return arrays["coeffs"].astype(np.float32) * scale[:, None, None, :] + offset[:, None, None, :]


def _affine_bound(arrays):
    return arrays["scale"].astype(np.float64) / 2 * (1 + 1e-5)


def _affine_gpu(arrays):
    return arrays["coeffs"], "f1", arrays["scale"] * 255.0, arrays["offset"].astype(np.float64)


def _thesis_gpu(arrays):  # int8 q stored as q + 128 in a normalized uint8 texture (as the thesis did)
    q = arrays["q_table"].astype(np.float64)[:, None].repeat(3, axis=1)
    layers = (arrays["coeffs"].astype(np.int16) + 128).astype(np.uint8)
    return layers, "f1", q * 255.0, -128.0 * q


def _half_gpu(arrays):
    k = arrays["coeffs"].shape[0]
    return arrays["coeffs"], "f2", np.ones((k, 3)), np.zeros((k, 3))


def _byte_encode(coeffs):
    return {"coeffs": np.clip(np.rint(coeffs), 0, 255).astype(np.uint8)}


def _byte_clipped(coeffs) -> int:
    return int(np.count_nonzero((coeffs < -0.5) | (coeffs >= 255.5)))


def _byte_bound(arrays):
    return np.full((arrays["coeffs"].shape[0], 3), 0.5)


def _byte_gpu(arrays):
    k = arrays["coeffs"].shape[0]
    return arrays["coeffs"], "f1", np.full((k, 3), 255.0), np.zeros((k, 3))


def _half_encode(coeffs):
    return {"coeffs": coeffs.astype(np.float16)}


def _plain_decode(arrays):
    return arrays["coeffs"].astype(np.float32)


def _half_clipped(coeffs) -> int:
    return int(np.count_nonzero(np.abs(coeffs) > np.finfo(np.float16).max))


def _half_bound(arrays):
    c = np.abs(arrays["coeffs"].astype(np.float64)).max(axis=(1, 2))
    return c * 2.0 ** -11 + 2.0 ** -24


@dataclass(frozen=True)
class Quantizer:
    name: str
    dtype: type  # of the stored coeffs
    params: dict  # extra stored arrays: name -> (dtype, shape as a function of K)
    encode: Callable[[np.ndarray], dict]
    decode: Callable[[dict], np.ndarray]
    error_bound: Callable[[dict], np.ndarray]
    # (arrays) -> (layers (K, H, W, 3) to upload, texture dtype, scale (K, 3), offset (K, 3)) with
    # value = fetch * scale + offset, where fetch is what the shader reads (uint8 / 255 for 'f1'
    # textures, the value itself for 'f2')
    gpu_layout: Callable[[dict], tuple]
    clipped: Callable[[np.ndarray], int] = lambda coeffs: 0  # coefficients encode() would clip


QUANTIZERS = {
    "thesis": Quantizer("thesis", np.int8, {"q_table": (np.float32, lambda k: (k,))},
                        _thesis_encode, _thesis_decode, _thesis_bound, _thesis_gpu, _thesis_clipped),
    "affine8": Quantizer("affine8", np.uint8, {"scale": (np.float32, lambda k: (k, 3)),
                                               "offset": (np.float32, lambda k: (k, 3))},
                         _affine_encode, _affine_decode, _affine_bound, _affine_gpu),
    "float16": Quantizer("float16", np.float16, {}, _half_encode, _plain_decode, _half_bound, _half_gpu,
                         _half_clipped),
    "uint8": Quantizer("uint8", np.uint8, {}, _byte_encode, _plain_decode, _byte_bound, _byte_gpu, _byte_clipped),
}
