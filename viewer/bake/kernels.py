"""Compiled loops (numba) of the bake's gather: what numpy would do in some twenty passes over each
block of rays, in one.

Per gather ray, Embree's closest-hit query is followed by the miss and back-face tests, the turn
of a double-sided triangle's back hit to its twin, and for a front hit the map from the hit's
barycentrics to its lightmap texel and that texel's row. In numpy those are some twenty passes
over the block (each 0.1 to 4 ns a ray; 17 ns a ray in all on thesis-room, against 60 ns inside
Embree), in one loop a few ns. The arithmetic is numpy's, operation for operation, in float32
(numba contracts no multiply-add into an FMA without fastmath): the results are bit for bit those
of the numpy mapping (tests/bake/test_bounce.py compares them with a plain numpy version).

Compiled on first use and kept in numba's cache (``cache=True``: next to this file, or numba's
user-wide cache where this folder cannot be written); the tracing processes load it when they
start (viewer/bake/parallel.py), before any ray is timed.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, boundscheck=False)
def gather_block(prim, u, v, ng, d, origins, j, i0, tfar, offset, face_uv, straddle_bits, twin, res, free, back,
                 fronts, texels, emit_face, emit, fix, fix_x, fix_y, fix_at):  # pragma: no cover - compiled
    """One block of gather rays after Embree's closest-hit query, in place.

    prim (n,) int32 primID (-1: miss; a back hit on a face with a twin becomes the twin, u and v
    swapped); u, v (n,) float32; ng (n, 3) float32 geometric normals; d (n, 3) float32 directions;
    origins (T, M, 3) float32 the texels' ray origins, ray i of the block leaving from
    origins[i0 + i, j]; tfar (n,) float32 the hits' distances; offset (metres);
    face_uv (F, 6) float32 (texel x = c0 + c1 u + c2 v, y = c3 + c4 u + c5 v); straddle_bits
    (H*W/8,) uint8, a bit per atlas texel whose nearest covered texel straddles a wall (little
    bit order; an empty array: none does); twin (F,) int32 or an empty array (no twins); res W.
    Adds 1 to free[i] on a miss, to back[i] on a back hit and to fronts[i] on a front hit on a
    texel whose bit is not set (all three (n,) counters of one integer type); writes texels[i] (n,)
    int32: the flat atlas index y W + x of the texel a front hit lands on, -1 for a miss or a back
    hit; adds emit_face[prim] (F, 3) float32 to emit[i] (n, 3) float32 for a front hit where
    emit_face has rows. Returns s, the number of front hits on texels whose bit is set: fix[:s]
    their indices in the block, fix_x, fix_y[:s] their atlas texel coordinates (before
    truncation), fix_at[:s] (3,) float32 the hit points moved ``offset`` off the face toward the
    ray's side (in float64, as numpy did it: o + d tfar in float32, then the unit normal turned
    against d, times offset)."""
    n = prim.shape[0]
    top = res - 1
    twins = twin.shape[0] > 0
    emits = emit_face.shape[0] > 0
    straddlers = straddle_bits.shape[0] > 0
    s = 0
    for i in range(n):
        p = prim[i]
        if p < 0:
            free[i] += 1
            texels[i] = -1
            continue
        # d . Ng summed left to right in float32, as einsum("ij,ij->i") does
        dot = d[i, 0] * ng[i, 0] + d[i, 1] * ng[i, 1]
        dot = dot + d[i, 2] * ng[i, 2]
        if dot > 0:  # a back face
            if twins and twin[p] >= 0:  # the back of a double-sided triangle: the front of its twin
                p = twin[p]
                prim[i] = p
                t = u[i]
                u[i] = v[i]
                v[i] = t
            else:
                back[i] += 1
                texels[i] = -1
                continue
        # x = (c1 u + c0) + c2 v, the order of the complex64 sums of the numpy mapping
        x = face_uv[p, 1] * u[i] + face_uv[p, 0]
        x = x + face_uv[p, 2] * v[i]
        y = face_uv[p, 4] * u[i] + face_uv[p, 3]
        y = y + face_uv[p, 5] * v[i]
        ix = min(max(np.int32(x), 0), top)  # truncation toward zero, as astype(np.int32)
        iy = min(max(np.int32(y), 0), top)
        texel = iy * res + ix
        texels[i] = texel
        if straddlers and (straddle_bits[texel >> 3] >> (texel & 7)) & 1:
            fix[s] = i
            fix_x[s] = x
            fix_y[s] = y
            n0, n1, n2 = np.float64(ng[i, 0]), np.float64(ng[i, 1]), np.float64(ng[i, 2])
            side = np.float64(d[i, 0]) * n0 + np.float64(d[i, 1]) * n1
            side = side + np.float64(d[i, 2]) * n2
            sign = 1.0 if side > 0 else (-1.0 if side < 0 else 0.0)
            length = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
            f = -sign / max(length, 1e-30)
            for c in range(3):
                p32 = origins[i0 + i, j, c] + d[i, c] * tfar[i]
                fix_at[s, c] = np.float32(np.float64(p32) + (np.float64(ng[i, c]) * f) * offset)
            s += 1
        else:
            fronts[i] += 1
        if emits:
            for c in range(3):
                emit[i, c] += emit_face[p, c]
    return s


@njit(cache=True, nogil=True, boundscheck=False)
def counts_per_row(hits, keep_row, counts, a, b):  # pragma: no cover - compiled
    """counts[i] = how many of texel i's hits are non-negative (hits (M, T) int32: ray k of texel i
    at hits[k, i], the hit texel's row or -1), 0 where not keep_row[i]; for texels a..b."""
    m = hits.shape[0]
    for i in range(a, b):
        counts[i] = 0
    for k in range(m):
        for i in range(a, b):
            counts[i] += hits[k, i] >= 0
    for i in range(a, b):
        if not keep_row[i]:
            counts[i] = 0


@njit(cache=True, nogil=True, boundscheck=False)
def csr_rows(hits, keep_row, indptr, indices, a, b):  # pragma: no cover - compiled
    """The gather operator's CSR rows from its hits (M, T) int32: for every texel i of a..b with
    keep_row[i], its non-negative hits in ray order go to indices[indptr[i]:indptr[i + 1]] (indptr
    (T + 1,) int64, the running sum of counts_per_row). indices has one slot more at its end, where
    the hits that are not kept are written (no branch to mispredict). Texels are taken 16 at a
    time, ray by ray: one cache line of hits a ray (measured: 2x faster than texel by texel, whose
    M loads a texel are M cache lines)."""
    m = hits.shape[0]
    scratch = indices.shape[0] - 1
    pos = np.empty(16, dtype=np.int64)
    for i0 in range(a, b, 16):
        n = min(b, i0 + 16) - i0
        for j in range(n):
            pos[j] = indptr[i0 + j] if keep_row[i0 + j] else scratch
        for k in range(m):
            for j in range(n):
                v = hits[k, i0 + j]
                p = pos[j]
                ok = v >= 0 and p != scratch
                indices[p if ok else scratch] = v
                pos[j] = p + 1 if ok else p


@njit(cache=True, nogil=True, boundscheck=False)
def to_rows(indices, row_of_texel, a, b):  # pragma: no cover - compiled
    """indices[a:b] (atlas texels) -> row_of_texel[indices[a:b]], in place: one load after the other
    that waits on none (in the tracing loop the same loads cost 5 ns a ray, measured on
    thesis-room: a 4 MB table, read between Embree's queries)."""
    for q in range(a, b):
        indices[q] = row_of_texel[indices[q]]


@njit(cache=True, nogil=True, boundscheck=False)
def set_all(out, value, a, b):  # pragma: no cover - compiled
    """out[a:b] = value, without the GIL (numpy's fill holds it)."""
    for q in range(a, b):
        out[q] = value


@njit(cache=True, nogil=True, boundscheck=False)
def border_texels(x, y, chart, valid, code, out):  # pragma: no cover - compiled
    """The valid texels with a 4-neighbour that is not a valid texel of their chart (bounce._fill):
    their indices go to out[:n], in index order; returns n. x, y, chart (T,) int64, valid (T,) bool;
    code (H + 2, W + 2) int32 zeros, filled here with chart + 1 of each valid texel (a margin of
    zeros around the atlas)."""
    t = x.shape[0]
    for i in range(t):
        if valid[i]:
            code[y[i] + 1, x[i] + 1] = chart[i] + 1
    n = 0
    for i in range(t):
        if valid[i]:
            yy, xx = y[i] + 1, x[i] + 1
            own = code[yy, xx]
            if code[yy, xx - 1] != own or code[yy, xx + 1] != own or code[yy - 1, xx] != own \
                    or code[yy + 1, xx] != own:
                out[n] = i
                n += 1
    return n


@njit(cache=True, nogil=True, boundscheck=False)
def turn_directions(frame, local, a, b, out):  # pragma: no cover - compiled
    """out[k, i - a] = direction k of ``local`` (K, 3) float32 (tangent-frame coordinates) turned
    into the world by texel i's frame (raytrace.sky_frames: frame[3 i + axis] = (tx, ty, n)[axis]),
    for texels a..b: (tx l0 + ty l1) + n l2 per axis, in float32 in that order, so that a texel's
    direction does not depend on which rows a call gets (a BLAS product's float32 results do).
    Each texel's frame is read once for all K directions: read once per direction, the frames'
    memory traffic cost 6-7 ns a ray here."""
    kk = local.shape[0]
    for i in range(a, b):
        r = 3 * i
        o = i - a
        x0, x1, x2 = frame[r, 0], frame[r, 1], frame[r, 2]
        y0, y1, y2 = frame[r + 1, 0], frame[r + 1, 1], frame[r + 1, 2]
        z0, z1, z2 = frame[r + 2, 0], frame[r + 2, 1], frame[r + 2, 2]
        for k in range(kk):
            l0, l1, l2 = local[k, 0], local[k, 1], local[k, 2]
            out[k, o, 0] = (x0 * l0 + x1 * l1) + x2 * l2
            out[k, o, 1] = (y0 * l0 + y1 * l1) + y2 * l2
            out[k, o, 2] = (z0 * l0 + z1 * l1) + z2 * l2


def warm() -> None:
    """Compile the gather's loops (or load them from numba's cache) for the argument types the bake
    passes (raytrace.gather_free_count: uint8 counters, int32 tables, float32 arrays, all
    C-contiguous; bounce.build_operator), so that no ray waits for them."""
    one_i, one_f = np.zeros(1, dtype=np.int32), np.zeros(1, dtype=np.float32)
    vec3 = np.zeros((1, 3), dtype=np.float32)
    none3 = np.zeros((0, 3), dtype=np.float32)
    counter = np.zeros(1, dtype=np.uint8)
    gather_block(one_i - 1, one_f, one_f, vec3, vec3, np.zeros((1, 1, 3), dtype=np.float32), 0, 0, one_f, 0.0,
                 np.zeros((1, 6), dtype=np.float32), np.zeros(1, dtype=np.uint8),
                 np.zeros(0, dtype=np.int32), 1, counter, counter.copy(), counter.copy(), one_i.copy(), none3, none3,
                 np.zeros(1, dtype=np.int64), one_f.copy(), one_f.copy(), vec3.copy())
    turn_directions(np.zeros((3, 3), dtype=np.float32), vec3.copy(), 0, 1, np.zeros((1, 1, 3), dtype=np.float32))
    hits, keep = np.zeros((1, 1), dtype=np.int32), np.ones(1, dtype=bool)
    to_rows(np.zeros(1, dtype=np.int32), one_i.copy(), 0, 1)
    set_all(one_f.copy(), np.float32(1.0), 0, 1)
    one_l = np.zeros(1, dtype=np.int64)
    border_texels(one_l, one_l, one_l, keep, np.zeros((3, 3), dtype=np.int32), one_l.copy())
    counts = np.zeros(1, dtype=np.int64)
    counts_per_row(hits, keep, counts, 0, 1)
    csr_rows(hits, keep, np.array([0, 1], dtype=np.int64), np.zeros(2, dtype=np.int32), 0, 1)
