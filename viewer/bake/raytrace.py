"""Ray-traced lighting with embreex: shadow rays toward the sun and the sky term.

Lighting model (linear light, documented in README.md):

    L(texel, p) = SUN_RGB * max(N . s(p), 0) * V_sun(texel, p)
                + SKY_RGB * V_sky(texel) * sky_scale(p)

* ``s(p)`` is ``toward_sun(p)``, a directional light (docs/formats.md).
* ``V_sun`` is the fraction of the texel's jittered points that see the sun: shadow rays
  from ``SHADOW_RAYS`` points spread over the texel's square (offset along the geometric
  normal against self-shadowing), so shadow edges are anti-aliased.
* ``V_sky`` is the texel's cosine-weighted sky visibility (ambient occlusion with rays of
  unlimited length), traced once per bake from ``SKY_RAYS`` directions.
* ``sky_scale(p)`` dims the sky toward sunrise and sunset (viewer.light.SunLight).
"""

from __future__ import annotations

import time

import numpy as np

from viewer import constants
from viewer.bake.gbuffer import halton


class OcclusionTracer:
    """An Embree scene of the triangles; counts rays and the seconds spent inside Embree.

    embreex traces one ray at a time holding the GIL: viewer/bake/parallel.py runs several
    of these in processes to use every core.
    """

    def __init__(self, triangles: np.ndarray):
        from embreex.mesh_construction import TriangleMesh
        from embreex.rtcore_scene import EmbreeScene

        self._scene = EmbreeScene()
        self._mesh = TriangleMesh(self._scene, np.ascontiguousarray(triangles, dtype=np.float32))
        self.rays = 0
        self.embree_s = 0.0

    def occluded(self, origins: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """(n, 3) float32 C-contiguous origins and unit directions -> (n,) bool, True if blocked."""
        start = time.perf_counter()
        hit = self._scene.run(origins, directions, query="OCCLUDED")
        self.embree_s += time.perf_counter() - start
        self.rays += len(origins)
        return hit == 0  # embreex: 0 occluded, -1 free

    def segments_occluded(self, origins: np.ndarray, directions: np.ndarray, lengths: np.ndarray) -> np.ndarray:
        """Occlusion of segments: (n, 3) float32 C-contiguous origins, unit directions and (n,) float32
        lengths (the rays' tfar) -> (n,) bool, True if something lies on the segment."""
        start = time.perf_counter()
        hit = self._scene.run(origins, directions, dists=lengths, query="OCCLUDED")
        self.embree_s += time.perf_counter() - start
        self.rays += len(origins)
        return hit == 0

    def closest(self, origins: np.ndarray, directions: np.ndarray, dists: np.ndarray | None = None) -> dict:
        """Closest-hit query: dict of primID (n,) int32 (-1: miss), u, v (n,) float32 barycentrics
        (P = (1-u-v) v0 + u v1 + v v2), Ng (n, 3) float32 geometric normal (the winding's), tfar (n,)
        float32 the hit's distance. ``dists`` (n,) float32: the rays end there (segments)."""
        start = time.perf_counter()
        if dists is None:
            out = self._scene.run(origins, directions, output=1)
        else:
            out = self._scene.run(origins, directions, dists=dists, output=1)
        self.embree_s += time.perf_counter() - start
        self.rays += len(origins)
        return out


def _orthonormal_basis(n: np.ndarray):
    """Tangent frames for unit normals (n, 3) (Duff et al. 2017, branchless)."""
    sign = np.where(n[:, 2] >= 0.0, 1.0, -1.0)
    a = -1.0 / (sign + n[:, 2])
    b = n[:, 0] * n[:, 1] * a
    t = np.stack([1.0 + sign * n[:, 0] ** 2 * a, sign * b, -sign * n[:, 0]], axis=1)
    bt = np.stack([b, sign + n[:, 1] ** 2 * a, -n[:, 1]], axis=1)
    return t, bt


def constant_directions(direction: np.ndarray, count: int) -> np.ndarray:
    """(count, 3) float32 view repeating one direction, without copying (stride 0)."""
    one = np.ascontiguousarray(direction, dtype=np.float32).reshape(3)
    return np.lib.stride_tricks.as_strided(one, shape=(count, 3), strides=(0, one.itemsize), writeable=True)


def _count_per_row(flags: np.ndarray) -> np.ndarray:
    """(L, M) bool -> (L,) count of True per row; a popcount when M is 1, 2, 4 or 8."""
    m = flags.shape[1]
    as_int = {1: np.uint8, 2: np.uint16, 4: np.uint32, 8: np.uint64}.get(m)
    if as_int is not None and flags.flags.c_contiguous:
        return np.bitwise_count(flags.view(as_int).reshape(-1))
    return flags.sum(axis=1, dtype=np.uint16)


def sky_frames(normals: np.ndarray) -> np.ndarray:
    """Per texel, the tangent frame its sky rays are turned into: (3T, 3) float32 with
    frame[3t + axis] = (tx, ty, n)[axis], so that frame[3t:3t+3] @ local -> world.

    tx, ty are rotated about the normal by a per-texel angle (fixed seed), so neighbouring texels
    sample different directions without noise in the set itself.
    """
    n = normals.astype(np.float64)
    t = len(n)
    tx, ty = _orthonormal_basis(n)
    angle = np.random.default_rng(constants.JITTER_SEED + 1).random(t) * 2.0 * np.pi
    c, s = np.cos(angle)[:, None], np.sin(angle)[:, None]
    tx, ty = c * tx + s * ty, c * ty - s * tx
    return np.stack([tx, ty, n], axis=2).reshape(t * 3, 3).astype(np.float32)


def sky_directions(rays: int) -> np.ndarray:
    """(rays, 3) float32: a stratified Halton set mapped to the cosine-weighted hemisphere
    (Malley's method), in the tangent frame (z along the normal)."""
    h = halton(rays)
    r = np.sqrt(h[:, 0])
    phi = 2.0 * np.pi * h[:, 1]
    return np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(np.maximum(0.0, 1.0 - h[:, 0]))], axis=1).astype(np.float32)


def sky_free_count(tracer, origins: np.ndarray, frame: np.ndarray, local: np.ndarray, first: int = 0) -> np.ndarray:
    """(T,) float32: how many of the rays ``local`` see the sky from each texel. Ray k of the set
    leaves from jittered point (first + k) mod M. origins (T, M, 3); frame (3T, 3) (sky_frames)."""
    t, m = origins.shape[:2]
    free = np.zeros(t, dtype=np.int32)
    for k in range(len(local)):
        d = (frame @ local[k]).reshape(t, 3)
        o = np.ascontiguousarray(origins[:, (first + k) % m])
        free += ~tracer.occluded(o, d)
    return free.astype(np.float32)


def gather_free_count(tracer, origins: np.ndarray, frame: np.ndarray, local: np.ndarray, first: int, gather: dict,
                      a: int = 0) -> np.ndarray:
    """sky_free_count with closest-hit rays that also record the bounce light's gather: for ray
    k of the set (global index first + k), gather["hits"][first + k, a + i] = the atlas texel
    (flat index y W + x) that the ray from texel a + i first hits on a front face (a hit on a
    straddling texel: the texel of its window on the hit's side, resolve_straddling), -1 for a
    miss, a back face or a straddler's hit that sees no texel; gather["back"][a + i] += back-face
    hits; gather["fronts"][a + i] (optional) += the hits recorded (those not -1); gather["emit"][a +
    i] += the hit face's emission. ``gather`` also holds the hit -> texel tables: "face_uv" (F, 6)
    float32 texel x = c0 + c1 u + c2 v, y = c3 + c4 u + c5 v; "resolution" W; "face_emit" (F, 3)
    float32 or None; "face_twin" (F,) int32 (optional, bounce.face_twins); where texels straddle
    walls, the tables of bounce.resolve_tables ("straddle_bits", "resolve", ...) and "row_of_texel"
    (H*W,) int32 (gather_tables; the row of each atlas texel's nearest covered texel).

    Per ray this is Embree's closest-hit query and two compiled loops over each block of
    GATHER_BLOCK rays: the rays' directions (kernels.turn_directions: 1 ns a ray, where a BLAS
    product over the call's rows cost 7) and the rest (kernels.gather_block: the tests, the
    twins, the map to texels, bit for bit the numpy mapping it replaced; the hit texels' rows are
    looked up later, bounce.build_operator). Hits on straddling texels are taken to the hit's side
    after the loop, all of the call's at once
    (resolve_straddling: its Python and numpy work per batch cost 7 ns a ray on thesis-room when it
    ran once per block)."""
    from viewer.bake.kernels import gather_block, turn_directions

    t, m = origins.shape[:2]
    kk = len(local)
    count = np.uint8 if kk < 256 else np.int32  # per-call counters
    free = np.zeros(t, dtype=count)
    back_count = np.zeros(t, dtype=count)
    fronts = np.zeros(t, dtype=count)
    straddle_bits = gather.get("straddle_bits")
    straddle_bits = np.zeros(0, dtype=np.uint8) if straddle_bits is None else straddle_bits
    none3 = np.zeros((0, 3), dtype=np.float32)
    emit_face = gather.get("face_emit")
    emit_face = none3 if emit_face is None else np.ascontiguousarray(emit_face, dtype=np.float32)
    emit = gather["emit"][a:a + t] if len(emit_face) else none3
    twin = gather.get("face_twin")
    twin = np.zeros(0, dtype=np.int32) if twin is None else np.ascontiguousarray(twin, dtype=np.int32)
    res = int(gather["resolution"])
    hits = gather["hits"]
    face_uv = np.ascontiguousarray(gather["face_uv"], dtype=np.float32)
    block = max(1, min(t, constants.GATHER_BLOCK))
    fix = np.empty(block, dtype=np.int64)
    fix_x, fix_y = np.empty(block, dtype=np.float32), np.empty(block, dtype=np.float32)
    fix_at = np.empty((block, 3), dtype=np.float32)
    offset = float(gather["offset"][0]) if "offset" in gather else 0.0
    dirs = np.empty((kk, block, 3), dtype=np.float32)
    local = np.ascontiguousarray(local, dtype=np.float32)
    straddling = []
    for i0 in range(0, t, block):  # a block of texels, all the call's rays from each
        i1 = min(t, i0 + block)
        turn_directions(frame, local, i0, i1, dirs)  # each texel's frame read once for the K rays
        for k in range(kk):
            j = (first + k) % m
            d = dirs[k, :i1 - i0]
            out = tracer.closest(origins[i0:i1, j], d)  # a strided view: embreex reads it in place
            texels = hits[first + k, a + i0:a + i1]
            s = gather_block(out["primID"], out["u"], out["v"], out["Ng"], d, origins, j, i0, out["tfar"], offset,
                             face_uv, straddle_bits, twin, res, free[i0:i1], back_count[i0:i1], fronts[i0:i1],
                             texels, emit_face, emit[i0:i1], fix, fix_x, fix_y, fix_at)
            if s:  # hits on texels that straddle a wall: taken to the hit's side after the loop
                fs = fix[:s]  # rows of the block
                straddling.append((np.full(s, first + k), i0 + fs, fix_at[:s].copy(), fix_x[:s].copy(),
                                   fix_y[:s].copy(), texels[fs], out["primID"][fs]))
    if straddling:  # one batch for the call: a texel on the hit's side, or -1 (no hit)
        ray, row, at, xf, yf, texel, prim = (np.concatenate(x) for x in zip(*straddling))
        slot = gather["resolve"][gather["row_of_texel"][texel]]
        found = resolve_straddling(tracer, gather, at, xf, yf, slot, gather["face_charts"][prim, 0])
        hits[ray, a + row] = found
        np.add.at(fronts, row, (found >= 0).astype(count))
    gather["back"][a:a + t] += back_count
    if "fronts" in gather:
        gather["fronts"][a:a + t] += fronts
    return free.astype(np.float32)


def window_offsets(radius: int) -> np.ndarray:
    """(C, 2) int (dy, dx): the offsets of a (2 radius + 1)^2 window without its centre."""
    r = int(radius)
    return np.array([(dy, dx) for dy in range(-r, r + 1) for dx in range(-r, r + 1) if dy or dx], dtype=np.int64)


def segments_blocked(tracer, a: np.ndarray, b: np.ndarray, chart: np.ndarray, face_charts: np.ndarray,
                     passes: int = constants.SEGMENT_OWN_CHART_PASSES) -> np.ndarray:
    """(n,) bool: the segment a -> b ((n, 3) float32 each) meets a face of another chart than
    ``chart`` (n,). Faces of the segment's own chart are passed through (up to ``passes`` of them):
    a chord between two points just above a convexly curved chart dips under its facets, and that
    is no wall. face_charts (F, 2): each face's chart and its double-sided twin's (bounce.face_charts;
    the back copy of the own chart is no wall either). tracer: OcclusionTracer."""
    o = np.ascontiguousarray(a, dtype=np.float32)
    d = np.asarray(b, dtype=np.float32) - o
    rest = np.sqrt(np.einsum("ij,ij->i", d, d))
    d /= np.maximum(rest, np.float32(1e-30))[:, None]
    step = np.float32(1e-6) * max(float(rest.max(initial=0.0)), 1e-30)  # past a face of the own chart
    blocked = np.zeros(len(o), dtype=bool)
    rows = np.arange(len(o))
    chart = np.asarray(chart)
    for i in range(passes):
        if not len(rows):
            break
        out = tracer.closest(o, d, rest)
        prim = out["primID"]
        hit = (prim >= 0) & (rest > 0)
        other = hit & (face_charts[prim, 0] != chart) & (face_charts[prim, 1] != chart)
        blocked[rows[other]] = True
        again = np.flatnonzero(hit & ~other)  # through a face of the own chart: on from just past it
        if i + 1 == passes or not len(again):
            break
        t = out["tfar"][again] + step
        rows, chart = rows[again], chart[again]
        d = np.ascontiguousarray(d[again])
        o = np.ascontiguousarray(o[again] + d * t[:, None])
        rest = rest[again] - t
    return blocked


def resolve_straddling(tracer, gather: dict, points: np.ndarray, xf: np.ndarray, yf: np.ndarray,
                       slot: np.ndarray, chart: np.ndarray) -> np.ndarray:
    """Atlas texels (flat y W + x) for gather hits that landed on straddling texels
    (bounce.resolve_tables): the texel of the straddler's window nearest to the hit (in the atlas)
    whose centre the hit point sees (segments_blocked), -1 where it sees none (the hit adds
    nothing). points (n, 3) float32 hit
    points offset toward the ray's side; xf, yf (n,) the hits' atlas texel coordinates; slot (n,)
    index into the straddlers' tables; chart (n,) the hit face's chart."""
    cand = gather["resolve_cand"][slot]  # (n, C) rows or -1
    radius = int(round((np.sqrt(cand.shape[1] + 1) - 1) / 2))
    offs = window_offsets(radius)
    res = int(gather["resolution"])
    texel = gather["resolve_texel"][slot].astype(np.int64)
    cx = (texel % res)[:, None] + offs[None, :, 1] + 0.5
    cy = (texel // res)[:, None] + offs[None, :, 0] + 0.5
    dist = (cx - xf[:, None]) ** 2 + (cy - yf[:, None]) ** 2
    dist[cand < 0] = np.inf
    order = np.argsort(dist, axis=1, kind="stable")
    step = offs[:, 0] * res + offs[:, 1]  # the window's texels, in the atlas
    out = np.full(len(slot), -1, dtype=np.int32)
    todo = np.arange(len(slot))
    for j in range(cand.shape[1]):
        o = order[todo, j]
        c = cand[todo, o]
        todo, c, o = todo[c >= 0], c[c >= 0], o[c >= 0]  # sorted: once a hit has no candidate left it has none after
        if not len(todo):
            break
        blocked = segments_blocked(tracer, points[todo], gather["centre"][c], chart[todo], gather["face_charts"])
        out[todo[~blocked]] = texel[todo[~blocked]] + step[o[~blocked]]
        todo = todo[blocked]
    return out


def sky_visibility(tracer, origins: np.ndarray, normals: np.ndarray, rays: int, progress=None,
                   chunk: int = 8, frame: np.ndarray | None = None) -> np.ndarray:
    """Cosine-weighted fraction of the hemisphere above each texel that sees the sky.

    origins (T, M, 3) float32 offset jittered points; normals (T, 3) unit shading normals
    -> (T,) float32. Directions: sky_directions(rays) in each texel's sky_frames frame; ray k
    leaves from jittered point k mod M. ``tracer``: a TracePool (viewer/bake/parallel.py), whose
    processes share the rows of each chunk of ``chunk`` ray directions. ``frame``: sky_frames(normals)
    where the caller has it already.
    """
    frame = sky_frames(normals) if frame is None else frame
    local = sky_directions(rays)
    free = np.zeros(len(origins), dtype=np.float64)
    for first in range(0, rays, chunk):
        part = local[first:first + chunk]
        free += tracer.sky_free_count(frame, part, first)
        if progress is not None:
            progress(len(part))
    return (free / rays).astype(np.float32)


def sun_visibility(tracer: OcclusionTracer, origins: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Fraction of each texel's jittered points that see the sun.

    origins (T, M, 3) float32 C-contiguous (traced in place, no copy); direction (3,) unit
    -> (T,) float32 in [0, 1].
    """
    m = origins.shape[1]
    o = origins.reshape(-1, 3)
    blocked = tracer.occluded(o, constant_directions(direction, len(o))).reshape(-1, m)
    return 1.0 - _count_per_row(blocked).astype(np.float32) * np.float32(1.0 / m)
