"""Encoded files (SPEC.md "dynlight-coeffs"): encode a bake, read and validate, expand.

Arrays: ``coeffs`` (K, H, W, 3) in the quantizer's dtype, the quantizer's parameters
(``scale``/``offset`` (K, 3) float32 for affine8, ``q_table`` (K,) float32 for thesis), and,
copied from the bake so that a viewer needs only the scene and this file, ``mask`` (H, W)
bool and ``uv`` (F, 3, 2) float32.

Meta: ``format``, ``version``, ``transform`` ("dct2-ortho", along time over the stored sample
values 0..255 minus ``center`` = 128, as the thesis did), ``quantizer``, ``prefilter``, ``N``,
``K``, ``H``, ``W``, ``center``, ``value_range`` [0, 255], ``clipped`` (how many coefficients the
quantizer clipped to its type's range; 0 for every combination encoding accepts), and ``bake``
(the source bake's meta).
"""

from __future__ import annotations

import sys

import numpy as np

from viewer.assets import read_npz
from viewer.codec.dct import encode_samples, reconstruct
from viewer.codec.prefilter import PREFILTERS, apply_prefilter
from viewer.codec.quantize import QUANTIZERS, thesis_max_samples
from viewer.errors import UserError

COEFFS_FORMAT = "dynlight-coeffs"
COEFFS_VERSION = 1
TRANSFORM = "dct2-ortho"
CENTER = 128.0  # subtracted before the transform, added back after (the thesis's "- 128")


def check_encode_options(n: int, keep: int, quantizer: str, prefilter: str) -> None:
    if quantizer not in QUANTIZERS:
        raise UserError(f"unknown quantizer {quantizer!r}: use one of {', '.join(QUANTIZERS)}")
    if prefilter not in PREFILTERS:
        raise UserError(f"unknown prefilter {prefilter!r}: use one of {', '.join(PREFILTERS)}")
    if not 1 <= keep <= n:
        raise UserError(f"--coeffs must be in [1, N] = [1, {n}], got {keep}")
    if quantizer == "thesis" and keep > 64:
        raise UserError(f"the thesis quantizer has 64 table entries; --coeffs {keep} is too many")
    if quantizer == "thesis" and n > thesis_max_samples(keep):
        raise UserError(f"the thesis quantizer supports N <= {thesis_max_samples(keep)} samples (its int8 DC term "
                        f"clips above: a white texel would decode darker), got N = {n}: use --quant affine8 or "
                        "float16, or fewer --samples")


def encode_memory_bytes(n: int, h: int, w: int, keep: int, prefilter: str = "none") -> int:
    """Peak memory of encoding an (N, H, W, 3) bake: the bake file read in full (samples and ~45
    bytes per texel of other arrays), the float32 coefficients with two same-sized temporaries
    (quantizing) and one more for a prefilter, the DCT's band of rows. Measured (peak RSS) at
    N = 256, 512x512: 0.56 GB with K = 32, affine8; 1.45 GB with K = 128, affine8, blur5 (this
    estimate: 0.77 and 2.1 GB)."""
    texels = h * w
    layers = 3 + (prefilter != "none")  # float32 (K, H, W, 3) arrays alive at once
    band = n * 32 * w * 3 * 4 * 2  # encode_samples' rows_per_chunk = 32, float32, with scipy's copy
    return 150 * 2**20 + texels * (3 * n + 45) + layers * keep * texels * 3 * 4 + band


def encode_bake(bake_meta: dict, bake_arrays: dict, keep: int, quantizer: str = "affine8",
                prefilter: str = "none", progress=None) -> tuple[dict, dict]:
    """Encode a bake's samples. Returns (meta, arrays) of an encoded file."""
    samples = bake_arrays["samples"]
    n, h, w = samples.shape[:3]
    check_encode_options(n, keep, quantizer, prefilter)
    coeffs = encode_samples(samples, keep, CENTER, progress=progress)
    coeffs = apply_prefilter(prefilter, coeffs, bake_arrays["mask"], bake_arrays.get("chart"))
    clipped = QUANTIZERS[quantizer].clipped(coeffs)
    if clipped:
        print(f"dynlight: warning: the {quantizer} quantizer clipped {clipped} of {coeffs.size} coefficients "
              "(their range exceeds its type)", file=sys.stderr)
    stored = QUANTIZERS[quantizer].encode(coeffs)
    meta = {
        "format": COEFFS_FORMAT,
        "version": COEFFS_VERSION,
        "transform": TRANSFORM,
        "quantizer": quantizer,
        "prefilter": prefilter,
        "N": int(n),
        "K": int(keep),
        "H": int(h),
        "W": int(w),
        "center": CENTER,
        "value_range": [0, 255],
        "clipped": int(clipped),
        "bake": bake_meta,
    }
    arrays = dict(stored)
    arrays["mask"] = bake_arrays["mask"]
    arrays["uv"] = bake_arrays["uv"]
    return meta, arrays


def _coeffs_expect(path, meta: dict, headers: dict) -> list[str]:
    """Check an encoded file's meta and declared shapes and dtypes (before reading); the keys to read."""
    if meta.get("format") != COEFFS_FORMAT:
        raise UserError(f"encoded file {path} has format {meta.get('format')!r}, expected {COEFFS_FORMAT!r}")
    if meta.get("version") != COEFFS_VERSION:
        raise UserError(f"encoded file {path} has version {meta.get('version')!r}; expected {COEFFS_VERSION}")
    if meta.get("transform") != TRANSFORM:
        raise UserError(f"encoded file {path} uses transform {meta.get('transform')!r}; this dynlight knows {TRANSFORM!r}")
    quant = QUANTIZERS.get(meta.get("quantizer"))
    if quant is None:
        raise UserError(f"encoded file {path} names unknown quantizer {meta.get('quantizer')!r}")
    n, k = meta.get("N"), meta.get("K")
    if not isinstance(n, int) or not isinstance(k, int) or not 1 <= k <= n:
        raise UserError(f"encoded file {path} has K = {k!r}, N = {n!r}; need integers with 1 <= K <= N")
    coeffs = headers.get("coeffs")
    if coeffs is None or len(coeffs.shape) != 4 or coeffs.shape[0] != k or coeffs.shape[3] != 3:
        shape = None if coeffs is None else list(coeffs.shape)
        raise UserError(f"encoded file {path}: 'coeffs' has shape {shape}, expected [K={k}, H, W, 3]")
    if coeffs.dtype != quant.dtype:
        raise UserError(f"encoded file {path}: 'coeffs' is {coeffs.dtype}, the {quant.name} quantizer stores "
                        f"{np.dtype(quant.dtype)}")
    h, w = coeffs.shape[1:3]
    if (meta.get("H"), meta.get("W")) != (h, w):
        raise UserError(f"encoded file {path}: meta says {meta.get('H')}x{meta.get('W')}, coeffs are {h}x{w}")
    for name, (dtype, shape_of) in quant.params.items():
        a = headers.get(name)
        if a is None or a.dtype != dtype or a.shape != shape_of(k):
            raise UserError(f"encoded file {path}: the {quant.name} quantizer needs {name!r} "
                            f"{np.dtype(dtype)}{list(shape_of(k))}")
    mask = headers.get("mask")
    if mask is None or mask.dtype != np.bool_ or mask.shape != (h, w):
        raise UserError(f"encoded file {path}: 'mask' must be ({h}, {w}) bool")
    uv = headers.get("uv")
    if uv is None or uv.dtype != np.float32 or len(uv.shape) != 3 or uv.shape[1:] != (3, 2):
        raise UserError(f"encoded file {path} lacks a (F, 3, 2) float32 'uv' array")
    center = meta.get("center")
    if not isinstance(center, (int, float)) or isinstance(center, bool) or not np.isfinite(center):
        raise UserError(f"encoded file {path} has no finite numeric 'center' in its meta")
    if meta.get("prefilter") not in PREFILTERS:
        raise UserError(f"encoded file {path} names unknown prefilter {meta.get('prefilter')!r}")
    return ["coeffs", *quant.params, "mask", "uv"]


def read_coeffs(path) -> tuple[dict, dict]:
    """Read and validate an encoded file; raises UserError with one line if anything is off.

    The meta and every member's declared shape and dtype are checked before any data is read
    (viewer/assets.py read_npz), the values (finite) after."""
    meta, arrays = read_npz(path, kind="encoded file", expect=lambda m, h: _coeffs_expect(path, m, h))
    quant = QUANTIZERS[meta["quantizer"]]
    for name in quant.params:
        if not np.isfinite(arrays[name]).all():
            raise UserError(f"encoded file {path}: {name!r} holds non-finite values")
    if arrays["coeffs"].dtype.kind == "f" and not np.isfinite(arrays["coeffs"]).all():
        raise UserError(f"encoded file {path}: 'coeffs' holds non-finite values")
    if not np.isfinite(arrays["uv"]).all():
        raise UserError(f"encoded file {path}: 'uv' holds non-finite values")
    return meta, arrays


def decoded_coeffs(meta: dict, arrays: dict) -> np.ndarray:
    """(K, H, W, 3) float32 coefficients after undoing the quantizer."""
    return QUANTIZERS[meta["quantizer"]].decode(arrays)


def expand(meta: dict, coeffs: np.ndarray, phase) -> np.ndarray:
    """Lightmap(s) at phase(s) in the samples' value range [0, 255], float32.

    ``coeffs`` from :func:`decoded_coeffs`; scalar phase -> (H, W, 3), (P,) -> (P, H, W, 3).
    """
    index = np.asarray(phase, dtype=np.float64) * meta["N"]
    out = reconstruct(coeffs, index, meta["N"])
    out += np.float32(meta["center"])
    return np.clip(out, 0.0, 255.0, out=out)
