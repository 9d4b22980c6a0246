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
CHUNK_TEXELS = 32768  # a cluster of more texels is fitted in chunks of this many (_fit_large)


def tile_index(h: int, w: int, tiles: int) -> np.ndarray:
    """(H, W) int32: the tile of every texel, row-major over ``tiles`` x ``tiles`` squares."""
    ty = (np.arange(h) * tiles) // h
    tx = (np.arange(w) * tiles) // w
    return (ty[:, None] * tiles + tx[None, :]).astype(np.int32)


def chart_clusters(mask: np.ndarray, tiles: int, chart: np.ndarray | None = None) -> np.ndarray:
    """(H, W) uint16: a cluster for every texel such that no chart is cut, each cluster one basis.

    A chart is ``chart`` (H, W) int (the bake's per-texel chart ids, padding texels holding the chart
    they were dilated from), or else a connected component (8-neighbours) of the covered texels
    ``mask`` (H, W) bool, padding texels taking the component of the nearest covered texel. Each
    chart goes whole into the cluster of the ``tiles`` x ``tiles`` tile (tile_index) that holds the
    centroid of its covered texels (of all its texels where none is covered); the clusters are
    numbered in the order of their tiles, without gaps, so there are at most tiles^2.

    Why charts and not tiles: a tile's basis ends at the tile's border, and so does its
    approximation error; on a smooth wall that crosses many tiles the error's steps show as faint
    bands at the tile borders. A chart's border is already a seam of the lightmap (the charts of
    one surface meet there through their padding), so a basis that ends there adds none."""
    from scipy import ndimage

    h, w = mask.shape
    covered = np.asarray(mask, bool)
    if chart is None:
        labels, count = ndimage.label(covered, structure=np.ones((3, 3), bool))
        labels = labels.astype(np.int64) - 1  # uncovered: -1
        if count and not covered.all():
            _, (iy, ix) = ndimage.distance_transform_edt(~covered, return_indices=True)
            labels = labels[iy, ix]
        elif not count:
            labels = np.zeros((h, w), np.int64)
    else:
        labels = np.asarray(chart).astype(np.int64)
        if labels.shape != (h, w):
            raise ValueError(f"chart ids {labels.shape} do not match the mask {mask.shape}")
    flat = labels.reshape(-1)
    _, dense = np.unique(flat, return_inverse=True)  # charts 0..C-1 (ids may be sparse or -1)
    dense = dense.reshape(-1)
    charts = int(dense.max()) + 1 if dense.size else 0
    ys, xs = np.divmod(np.arange(h * w), w)
    weight = covered.reshape(-1).astype(np.float64)
    n_cov = np.bincount(dense, weight, charts)
    n_all = np.bincount(dense, None, charts).astype(np.float64)
    use_all = n_cov == 0  # a chart of padding alone (no covered texel): its texels' own centroid
    wt = np.where(use_all[dense], 1.0, weight)
    total = np.where(use_all, n_all, n_cov)
    cy = np.bincount(dense, wt * (ys + 0.5), charts) / total
    cx = np.bincount(dense, wt * (xs + 0.5), charts) / total
    ty = np.clip((cy * tiles / h).astype(np.int64), 0, tiles - 1)
    tx = np.clip((cx * tiles / w).astype(np.int64), 0, tiles - 1)
    _, cluster_of_chart = np.unique(ty * tiles + tx, return_inverse=True)
    return cluster_of_chart.reshape(-1)[dense].reshape(h, w).astype(np.uint16)


def fit(samples: np.ndarray, mask: np.ndarray, layers: int, tiles: int = constants.PCA_TILES,
        progress=None, clusters: np.ndarray | None = None) -> dict:
    """The per-tile (or per-cluster) bases of (N, H, W, 3) uint8 samples over the covered texels
    ``mask`` (H, W).

    Returns {"basis": (T, N, L) float16, "mean": (T, N) float16, "coeffs": (L, H, W, 3) uint8,
    "offset": (T, L) float32, "step": (T, L) float32} with T = tiles^2, or, where ``clusters``
    (H, W) int gives every texel its cluster 0..T-1 (chart_clusters), T = clusters.max() + 1 and
    ``tiles`` unused. Uncovered texels get the code of their tile's coefficients of their own
    (dilated) samples, clipped to the covered texels' range. A tile with fewer covered texel
    channels than L keeps as many components as it has, the rest zero."""
    from viewer.threads import single_threaded_blas

    with single_threaded_blas():  # many small products: BLAS threads would only spin
        return _fit(samples, mask, layers, tiles, progress, clusters)


def _fit(samples, mask, layers, tiles, progress, clusters=None):
    n, h, w, c = samples.shape
    if not 1 <= layers <= n:
        raise ValueError(f"PCA layers must be 1..{n} (the samples), got {layers}")
    if clusters is None:
        tid = tile_index(h, w, tiles).reshape(-1)
        count = tiles * tiles
    else:
        tid = np.asarray(clusters).reshape(-1).astype(np.int64)
        if tid.shape != (h * w,) or tid.min() < 0:
            raise ValueError("clusters must be (H, W) indices >= 0")
        count = int(tid.max()) + 1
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
        used = np.repeat(covered[texels], c)
        if len(texels) > CHUNK_TEXELS:  # a cluster of a big chart: in chunks, not one float copy
            b, m, cfull = _fit_large(grouped[:, a:b_], used, layers)
        else:
            block = grouped[:, a:b_].astype(np.float32).transpose(1, 2, 0).reshape(-1, n)  # (texels * 3, N)
            y = block[used] if used.any() else block
            m = y.mean(axis=0)
            z = y - m
            b = _top_components(z.T @ z, layers)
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


def _top_components(scatter: np.ndarray, layers: int) -> np.ndarray:
    """(N, L) float32: the L leading eigenvectors of the (N, N) scatter matrix, largest first; those of
    a vanishing eigenvalue (below 1e-6 of the largest) zero, so that their layer stays zero."""
    n = scatter.shape[0]
    # the L largest eigenpairs, ascending; LAPACK's subset driver takes half the time of a full
    # decomposition at N = 128, L = 16
    vals, vecs = scipy.linalg.eigh(scatter, subset_by_index=[n - layers, n - 1], driver="evx", check_finite=False)
    b = np.ascontiguousarray(vecs[:, ::-1], dtype=np.float32)
    top = max(float(vals[-1]), 1e-30)
    b[:, vals[::-1] <= 1e-6 * top] = 0.0
    return b


def _fit_large(group: np.ndarray, used: np.ndarray, layers: int):
    """The basis, mean and coefficients of one big cluster: ``group`` (N, X, 3) uint8 its samples,
    ``used`` (3 X,) bool its covered texel channels. The same sums as the small path, made over
    chunks of CHUNK_TEXELS texels with the scatter accumulated in float64 (about 1/30 of the memory
    of one (3 X, N) float32 copy and its centred twin). -> (basis (N, L) float32, mean (N,) float32,
    coefficients (3 X, L) float32)."""
    n, x, c = group.shape
    any_used = bool(used.any())

    def chunks():
        for s in range(0, x, CHUNK_TEXELS):
            e = min(x, s + CHUNK_TEXELS)
            blk = group[:, s:e].astype(np.float32).transpose(1, 2, 0).reshape(-1, n)
            yield blk, (used[c * s:c * e] if any_used else np.ones(c * (e - s), bool))

    total, acc = 0, np.zeros(n, np.float64)
    for blk, u in chunks():
        acc += blk[u].sum(axis=0, dtype=np.float64)
        total += int(u.sum())
    m = (acc / max(total, 1)).astype(np.float32)
    scatter = np.zeros((n, n), np.float64)
    for blk, u in chunks():
        z = (blk[u] - m).astype(np.float64)
        scatter += z.T @ z
    b = _top_components(scatter, layers)
    cfull = np.empty((c * x, layers), np.float32)
    for i, (blk, _) in enumerate(chunks()):
        blk -= m
        cfull[i * c * CHUNK_TEXELS:i * c * CHUNK_TEXELS + len(blk)] = blk @ b
    return b, m, cfull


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
