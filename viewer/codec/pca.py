"""Principal components along time (PCA, the Karhunen-Loeve transform), globally or per tile
(clustered PCA as in Sloan et al. 2003, "Clustered principal components for precomputed
radiance transfer", with square atlas tiles for clusters).

A texel channel's N samples (8-bit codes) are a vector s in R^N. For each tile (``tiles`` x
``tiles`` squares of the atlas; ``tiles`` = 1 is a global basis) the mean m (N,) and the first L
eigenvectors B (N, L) of the covariance of its covered texel channels are the basis; a texel
channel keeps its L coefficients c = B^T (s - m), quantized per tile and layer to 8 bits (the
affine quantizer: offset the minimum, step (max - min) / 255). Red, green and blue share their
tile's basis. PCA is the rank-L approximation with the least squared error over the samples
(Eckart-Young), so it is the best that L layers of linear weights can do on the bake itself.

At a fractional sample index x the rows of m and B are interpolated linearly between the samples
around x, which is `lerp` of the rebuilt samples. Past the last sample (the wrap interval: the
sun is setting) they are extrapolated from the last two samples, as the light goes on toward
sunset there, not toward the next sunrise: lerp's blend toward sample 0 is its worst error
(docs/quality.md). The rebuild at any phase is therefore one weight per layer and tile,
``weights(x)`` (tiles, L) plus a bias (tiles,), and the GPU expands it like the DCT's layers.

Memory: L layers of H x W x 3 bytes, plus per tile the basis and mean (N (L + 1) float16) and the
quantizer's offset and step per layer (2 L float32).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

from viewer import constants

LEVELS = 255.0


def tile_index(h: int, w: int, tiles: int) -> np.ndarray:
    """(H, W) int32: the tile of every texel, row-major over ``tiles`` x ``tiles`` squares."""
    ty = (np.arange(h) * tiles) // h
    tx = (np.arange(w) * tiles) // w
    return (ty[:, None] * tiles + tx[None, :]).astype(np.int32)


def fit(samples: np.ndarray, mask: np.ndarray, layers: int, tiles: int = constants.PCA_TILES,
        progress=None) -> dict:
    """The per-tile bases of (N, H, W, 3) uint8 samples over the covered texels ``mask`` (H, W).

    Returns {"basis": (tiles^2, N, L) float16, "mean": (tiles^2, N) float16, "coeffs": (L, H, W, 3)
    uint8, "offset": (tiles^2, L) float32, "step": (tiles^2, L) float32}. Uncovered texels get the
    code of coefficient 0 of their tile (they are never looked at; dilation fills them upstream).
    A tile with fewer covered texel channels than L keeps as many components as it has, the rest
    zero."""
    from viewer.threads import single_threaded_blas

    with single_threaded_blas():  # many small products: BLAS threads would only spin
        return _fit(samples, mask, layers, tiles, progress)


def _fit(samples, mask, layers, tiles, progress):
    n, h, w, c = samples.shape
    if not 1 <= layers <= n:
        raise ValueError(f"PCA layers must be 1..{n} (the samples), got {layers}")
    tid = tile_index(h, w, tiles).reshape(-1)
    count = tiles * tiles
    basis = np.zeros((count, n, layers), np.float32)
    mean = np.zeros((count, n), np.float32)
    offset = np.zeros((count, layers), np.float32)
    step = np.ones((count, layers), np.float32)
    coeffs = np.zeros((h * w, c, layers), np.uint8)
    covered = mask.reshape(-1).astype(bool)
    order = np.argsort(tid, kind="stable")  # texels tile by tile, each tile's a contiguous run
    bounds = np.searchsorted(tid[order], np.arange(count + 1))
    grouped = samples.reshape(n, h * w, c)[:, order]  # one gather of every sample (N, H*W, 3) uint8
    for t in range(count):
        a, b_ = bounds[t], bounds[t + 1]
        if a == b_:
            continue
        texels = order[a:b_]
        block = grouped[:, a:b_].astype(np.float32).transpose(1, 2, 0).reshape(-1, n)  # (texels * 3, N)
        used = np.repeat(covered[texels], c)
        y = block[used] if used.any() else block
        m = y.mean(axis=0)
        z = y - m
        # the L largest eigenpairs of the (N, N) covariance (times the count), ascending; LAPACK's
        # subset driver takes half the time of a full decomposition at N = 128, L = 16
        vals, vecs = scipy.linalg.eigh(z.T @ z, subset_by_index=[n - layers, n - 1], driver="evx",
                                       check_finite=False)
        b = np.ascontiguousarray(vecs[:, ::-1], dtype=np.float32)
        top = max(float(vals[-1]), 1e-30)
        b[:, vals[::-1] <= 1e-6 * top] = 0.0  # no component there: the layer stays zero
        block -= m
        cfull = block @ b  # (texels * 3, L): every texel of the tile, uncovered ones too
        cused = cfull[used] if used.any() else cfull
        lo, hi = cused.min(axis=0), cused.max(axis=0)
        st = np.where(hi > lo, (hi - lo) / LEVELS, 1.0).astype(np.float32)
        q = np.clip(np.rint((cfull - lo) / st), 0, LEVELS).astype(np.uint8)
        coeffs[texels] = q.reshape(len(texels), c, layers)
        basis[t], mean[t], offset[t], step[t] = b, m, lo, st
        if progress is not None:
            progress(1)
    return {"basis": basis.astype(np.float16), "mean": mean.astype(np.float16),
            "coeffs": np.ascontiguousarray(coeffs.reshape(h, w, c, layers).transpose(3, 0, 1, 2)),
            "offset": offset, "step": step}


def rows_at(table: np.ndarray, index) -> np.ndarray:
    """Rows of a per-sample table (..., N, X) at fractional sample index ``index`` (scalar):
    linear between the samples around it, extrapolated from the last two past the last sample
    (index in (N - 1, N]). -> (..., X) float32."""
    t = np.asarray(table, dtype=np.float32)
    n = t.shape[-2]
    x = float(index)
    if n == 1:
        return t[..., 0, :]
    i0 = min(int(np.floor(x)), n - 2)
    f = np.float32(x - i0)
    return t[..., i0, :] * (1 - f) + t[..., i0 + 1, :] * f


def weights(arrays: dict, index) -> tuple[np.ndarray, np.ndarray]:
    """The rebuild at fractional sample index ``index`` as, per tile, one weight per stored layer
    (codes are multiplied by it) and a bias: value = bias[t] + sum_l weight[t, l] q_l.
    -> (weight (tiles^2, L) float32, bias (tiles^2,) float32)."""
    b = rows_at(arrays["basis"], index)  # (tiles^2, L)
    m = rows_at(arrays["mean"][:, :, None], index)[:, 0]  # (tiles^2,)
    weight = b * arrays["step"]
    bias = m + (b * arrays["offset"]).sum(axis=1)
    return weight.astype(np.float32), bias.astype(np.float32)


def rebuild_texels(q: np.ndarray, tid: np.ndarray, arrays: dict, index) -> np.ndarray:
    """The light in codes at fractional sample index ``index`` for X texels: q (X, 3, L) float32 their
    stored codes, tid (X,) their tiles, ``arrays`` the tables (basis, mean, offset, step) -> (X, 3)
    float32 (not clipped). The reference rebuild of the `pca` codec and of `sunvis`'s rest."""
    weight, bias = weights(arrays, index)
    out = np.einsum("xck,xk->xc", q, weight[tid])
    out += bias[tid][:, None]
    return out


def expand(arrays: dict, index) -> np.ndarray:
    """Python reference: the light in codes at fractional sample index ``index``, (H, W, 3) float32
    (not clipped)."""
    q = arrays["coeffs"]
    layers, h, w, c = q.shape
    tiles = int(round(np.sqrt(arrays["basis"].shape[0])))
    weight, bias = weights(arrays, index)
    tid = tile_index(h, w, tiles)
    out = np.einsum("lhwc,hwl->hwc", q.astype(np.float32), weight[tid])
    out += bias[tid][:, :, None]
    return out


def stored_bytes(arrays: dict) -> int:
    """Bytes the rebuild needs: the layers and every table."""
    return int(sum(arrays[k].nbytes for k in ("coeffs", "basis", "mean", "offset", "step")))
