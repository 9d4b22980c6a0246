"""Texel G-buffer: for every atlas texel, the surface point it stands for.

Triangles are rasterized in UV space in numpy, *conservatively*: a texel belongs to every
triangle that overlaps any part of its square, not only to those that cover its centre.
A texel that a chart's edge only partly covers therefore still gets a surface point (the
point of the triangle nearest to the texel's centre) and is lit like its neighbours, so no
dark seam shows where bilinear filtering reads chart borders.

Where several triangles overlap one texel (inside a chart, along shared edges) the texel's
centre goes to the triangle that contains it most deeply; each jittered sub-texel point
goes to whichever overlapping triangle is nearest to it (the one containing it, if any).
Points are always on the surface: they never leak under a wall or through a floor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from viewer import constants

_CHUNK_CANDIDATES = 1 << 21  # (texel, triangle) pairs tested at once; ~100 MB of temporaries


@dataclass
class TexelGBuffer:
    """Surface data of the covered texels.

    mask (H, W) bool; position, normal (H, W, 3) float32 (zero where unused); face (H, W)
    int32 (-1 where unused). ``texels`` (T,) int64 flat indices (y * W + x) of covered texels,
    in increasing order; ``points`` (M, T, 3) float32 jittered surface points inside each
    texel; ``point_normals`` (M, T, 3) float32 the geometric normal at each point.
    ``shared_texels`` counts texels overlapped by triangles of two different charts (0 when
    the atlas padding does its job).
    """

    mask: np.ndarray
    position: np.ndarray
    normal: np.ndarray
    face: np.ndarray
    texels: np.ndarray
    points: np.ndarray
    point_normals: np.ndarray
    point_face: np.ndarray
    point_bary: np.ndarray
    shared_texels: int


def _closest_barycentric(p, a, b, c):
    """Barycentric coordinates of the point of triangle abc nearest to p, and the squared distance.

    p, a, b, c: (n, 2) float64 -> ((n, 3) float64, (n,) float64). Exact for p inside.
    """
    v0, v1, v2 = b - a, c - a, p - a
    d00 = np.einsum("ij,ij->i", v0, v0)
    d01 = np.einsum("ij,ij->i", v0, v1)
    d11 = np.einsum("ij,ij->i", v1, v1)
    d20 = np.einsum("ij,ij->i", v2, v0)
    d21 = np.einsum("ij,ij->i", v2, v1)
    denom = d00 * d11 - d01 * d01
    denom = np.where(np.abs(denom) < 1e-30, 1e-30, denom)
    wb = (d11 * d20 - d01 * d21) / denom
    wc = (d00 * d21 - d01 * d20) / denom
    bary = np.stack([1.0 - wb - wc, wb, wc], axis=1)
    inside = (bary >= 0.0).all(axis=1)
    dist2 = np.zeros(len(p))
    out = ~inside
    if out.any():
        po, ao, bo, co = p[out], a[out], b[out], c[out]
        best_d2 = np.full(len(po), np.inf)
        best_bary = np.zeros((len(po), 3))
        # nearest point on each edge (segment), in barycentrics of the triangle
        for (s, e, i, j) in ((ao, bo, 0, 1), (bo, co, 1, 2), (co, ao, 2, 0)):
            se = e - s
            t = np.einsum("ij,ij->i", po - s, se) / np.maximum(np.einsum("ij,ij->i", se, se), 1e-30)
            t = np.clip(t, 0.0, 1.0)
            q = s + se * t[:, None]
            d2 = np.einsum("ij,ij->i", po - q, po - q)
            better = d2 < best_d2
            cand = np.zeros((len(po), 3))
            cand[:, i] = 1.0 - t
            cand[:, j] = t
            best_bary[better] = cand[better]
            best_d2[better] = d2[better]
        bary[out] = best_bary
        dist2[out] = best_d2
    return bary, dist2


def _candidates(uv_texels: np.ndarray, width: int, height: int):
    """All (texel, triangle) pairs whose square and triangle overlap (conservative test).

    Returns flat texel index (C,) int64, triangle (C,) int64, score (C,) float64: the smallest
    signed distance, in texels, from the texel centre to the triangle's edges (>= 0 inside).
    """
    a, b, c = uv_texels[:, 0], uv_texels[:, 1], uv_texels[:, 2]
    area2 = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    valid = np.abs(area2) > 1e-12
    lo = np.floor(uv_texels.min(axis=1)).astype(np.int64)
    hi = np.ceil(uv_texels.max(axis=1)).astype(np.int64)  # exclusive
    lo = np.clip(lo, 0, [width, height])
    hi = np.clip(hi, 0, [width, height])
    extent = np.where(valid[:, None], hi - lo, 0)
    counts = extent[:, 0] * extent[:, 1]
    tri_ids = np.flatnonzero(counts > 0)
    out_t, out_tri, out_score = [], [], []
    start = 0
    cum = np.cumsum(counts[tri_ids])
    while start < len(tri_ids):
        base = cum[start - 1] if start else 0
        stop = int(np.searchsorted(cum, base + _CHUNK_CANDIDATES, side="right"))
        stop = max(stop, start + 1)
        tris = tri_ids[start:stop]
        n = counts[tris]
        tri = np.repeat(tris, n)
        local = np.arange(int(n.sum()), dtype=np.int64) - np.repeat(np.cumsum(n) - n, n)
        w = extent[tri, 0]
        x = lo[tri, 0] + local % w
        y = lo[tri, 1] + local // w
        p = np.stack([x + 0.5, y + 0.5], axis=1)
        sign = np.sign(area2[tri])[:, None]
        corners = uv_texels[tri]
        keep = np.ones(len(tri), dtype=bool)
        score = np.full(len(tri), np.inf)
        for i in range(3):
            s = corners[:, i]
            e = corners[:, (i + 1) % 3]
            d = e - s
            length = np.maximum(np.linalg.norm(d, axis=1), 1e-30)
            # inward unit normal of edge s->e for a counter-clockwise triangle: (-dy, dx)
            nrm = sign * np.stack([-d[:, 1], d[:, 0]], axis=1) / length[:, None]
            dist = np.einsum("ij,ij->i", p - s, nrm)
            reach = 0.5 * (np.abs(nrm[:, 0]) + np.abs(nrm[:, 1]))  # half-texel square's support
            keep &= dist >= -reach - 1e-9
            score = np.minimum(score, dist)
        out_t.append((y * width + x)[keep])
        out_tri.append(tri[keep])
        out_score.append(score[keep])
        start = stop
    if not out_t:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    return np.concatenate(out_t), np.concatenate(out_tri), np.concatenate(out_score)


def halton(count: int) -> np.ndarray:
    """The first ``count`` points of the Halton (2, 3) sequence (skipping 0). (count, 2) in [0, 1)."""
    def radical_inverse(i, base):
        f, r = 1.0, 0.0
        while i > 0:
            f /= base
            r += f * (i % base)
            i //= base
        return r

    return np.array([[radical_inverse(i + 1, 2), radical_inverse(i + 1, 3)] for i in range(count)]).reshape(-1, 2)


def jitter_offsets(count: int, texel_count: int, seed: int = constants.JITTER_SEED) -> np.ndarray:
    """Sub-texel offsets in [-0.5, 0.5)^2 texels: a Halton (2, 3) set, rotated per texel.

    (count, texel_count, 2) float64. Stratified inside each texel, decorrelated between
    texels (Cranley-Patterson rotation from a fixed seed), so the same inputs give the same
    points.
    """
    points = halton(count)
    rotation = np.random.default_rng(seed).random((texel_count, 2))
    return np.mod(points[:, None, :] + rotation[None, :, :], 1.0) - 0.5


def rasterize(uv: np.ndarray, triangles: np.ndarray, corner_normals: np.ndarray, face_normals: np.ndarray,
              face_chart: np.ndarray, resolution: int, jitter: int, inset: float = 0.0) -> TexelGBuffer:
    """Build the texel G-buffer.

    uv (F, 3, 2) in [0, 1]; triangles (F, 3, 3) world positions; corner_normals (F, 3, 3);
    face_normals (F, 3) unit; face_chart (F,) chart index; ``jitter`` points per texel.
    ``inset`` (metres) moves each jittered point that far toward its triangle's centroid:
    points clamped onto a triangle's edge may lie exactly on other geometry (a wall's foot
    on the floor), where a ray could hit that geometry at distance 0.
    """
    width = height = int(resolution)
    uv_texels = uv.astype(np.float64) * np.array([width, height], dtype=np.float64)
    cand_t, cand_tri, cand_score = _candidates(uv_texels, width, height)

    # Sort candidates by texel, then deepest containment first, then triangle index.
    order = np.lexsort((cand_tri, -cand_score, cand_t))
    cand_t, cand_tri, cand_score = cand_t[order], cand_tri[order], cand_score[order]
    texels, first, per_texel = np.unique(cand_t, return_index=True, return_counts=True)
    best_tri = cand_tri[first]

    charts_here = face_chart[cand_tri]
    first_chart = np.repeat(charts_here[first], per_texel)
    shared = np.unique(cand_t[charts_here != first_chart]).size

    centres = np.stack([texels % width + 0.5, texels // width + 0.5], axis=1).astype(np.float64)
    corners = uv_texels[best_tri]
    bary, _ = _closest_barycentric(centres, corners[:, 0], corners[:, 1], corners[:, 2])
    position = np.einsum("ij,ijk->ik", bary, triangles[best_tri])
    normal = np.einsum("ij,ijk->ik", bary, corner_normals[best_tri])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-30)

    # Jittered points: each goes to the nearest of the triangles overlapping its texel.
    offsets = jitter_offsets(jitter, len(texels))
    multi = per_texel > 1
    multi_rows = np.flatnonzero(np.repeat(multi, per_texel))  # candidate rows of shared texels
    row_texel = np.repeat(np.arange(len(texels)), per_texel)[multi_rows]  # index into texels
    points = np.empty((jitter, len(texels), 3), dtype=np.float32)
    point_normals = np.empty((jitter, len(texels), 3), dtype=np.float32)
    point_face = np.empty((jitter, len(texels)), dtype=np.int32)
    point_bary = np.empty((jitter, len(texels), 3), dtype=np.float32)
    for j in range(jitter):
        p = centres + offsets[j]
        tri = best_tri.copy()
        if multi_rows.size:
            ct = cand_tri[multi_rows]
            cc = uv_texels[ct]
            _, d2 = _closest_barycentric(p[row_texel], cc[:, 0], cc[:, 1], cc[:, 2])
            pick = np.lexsort((multi_rows, d2, row_texel))
            owner, first_pick = np.unique(row_texel[pick], return_index=True)
            tri[owner] = ct[pick[first_pick]]
        cj = uv_texels[tri]
        bj, _ = _closest_barycentric(p, cj[:, 0], cj[:, 1], cj[:, 2])
        pj = np.einsum("ij,ijk->ik", bj, triangles[tri])
        if inset > 0.0:
            to_centroid = triangles[tri].mean(axis=1) - pj
            length = np.linalg.norm(to_centroid, axis=1, keepdims=True)
            pj += to_centroid * (np.minimum(inset, 0.5 * length) / np.maximum(length, 1e-30))
        points[j] = pj
        point_normals[j] = face_normals[tri]
        point_face[j] = tri
        point_bary[j] = bj

    def image(values, fill, dtype):
        out = np.full((height * width,) + values.shape[1:], fill, dtype=dtype)
        out[texels] = values
        return out.reshape((height, width) + values.shape[1:])

    return TexelGBuffer(
        mask=image(np.ones(len(texels), bool), False, bool),
        position=image(position.astype(np.float32), 0.0, np.float32),
        normal=image(normal.astype(np.float32), 0.0, np.float32),
        face=image(best_tri.astype(np.int32), -1, np.int32),
        texels=texels.astype(np.int64),
        points=points,
        point_normals=point_normals,
        point_face=point_face,
        point_bary=point_bary,
        shared_texels=int(shared),
    )
