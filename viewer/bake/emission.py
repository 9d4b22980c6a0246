"""Emissive surfaces in the bake: the per-texel exitance map, the light it casts (gathered and
sampled toward the emitters, combined by multiple importance sampling) as a constant part of the
direct term that bounces with the rest.

Units: an emitter's exitance M_e (emissiveFactor x KHR_materials_emissive_strength x
emissiveTexture x --emission-scale, linear, display units: 1 is the brightest storable value) is
a Lambertian radiance L_e = M_e / pi. The irradiance it gives a texel x is

    G_emit(x) = integral over the hemisphere of x of L_e(y(w)) cos(theta_x) dw.

Two estimators of it, both per texel of the atlas (the emitter is the piecewise constant
M_e(texel) of the map, texel_emission, as the bounces see every surface):

* the gather (bounce.py): M cosine-weighted rays, pdf p_b = cos(theta_x) / pi per solid angle; a
  ray that lands on emitter texel t adds w_b(x, t) M_e(t) / M. The operator's columns name the
  hit texels, so this part is (T o W_b) @ M_e, no per-ray work.
* next-event estimation: S points per texel, each one of the emitter texels' jittered G-buffer
  points, chosen with probability proportional to the texel's area x luminance (p_A = lum(t) / Phi
  per unit area, Phi = sum A lum), one occlusion ray toward it (a segment, tfar = its length);
  an unoccluded one adds w_l(x, t) L_e cos_x cos_y / r^2 / p_A / S. As a density per solid angle
  that is p_l = p_A r^2 / cos_y.

The weights are Veach's balance heuristic, w_b = M p_b / (M p_b + S p_l), w_l = S p_l / (M p_b + S p_l),
evaluated from the texel centres' positions and normals: the same function of (x, t) in both
estimators, so w_b + w_l = 1 for every pair and the sum is unbiased whatever the geometry inside a
texel; a small, bright light gets its light from the samples toward it (few gather rays find it),
a big or near one (a furnace, the wall beside a lamp) from the gather.

A texel's area is the world area of the surface its square covers (each overlapping triangle
clipped to the square in UV space, Sutherland-Hodgman, times the triangle's world-to-UV area
ratio): the same surface the gather maps onto the texel.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from viewer import constants

LUMINANCE = np.array([0.2126, 0.7152, 0.0722])  # Rec. 709 / sRGB primaries, linear light
_CHUNK_RAYS = 1 << 20  # light rays set up and traced at once (~150 MB of temporaries)
_COS_MIN = 1e-6  # cosines below this count as this in the MIS weights (grazing texel centres)


@dataclass
class Emitters:
    """The emitter texels (lum(M_e) > 0 and area > 0), sorted by cluster (the octahedral cell of their
    normal), then along a Morton curve of their atlas position (so that a stratum of the power CDF is
    a compact patch of an emitter's chart, not a band of rows)."""

    index: np.ndarray  # (E,) int64 index into g.texels of each emitter texel
    exitance: np.ndarray  # (E, 3) float64 M_e
    area: np.ndarray  # (E,) float64 m^2 of surface under the texel's square
    lum: np.ndarray  # (E,) float64 luminance of M_e
    cdf: np.ndarray  # (E,) float64 cumulative share of the power A lum / Phi (strictly increasing)
    table: np.ndarray  # (G,) int64 inverse-CDF guide: the first e with cdf[e] > i / G
    centre: np.ndarray  # (E, 3) float64 the texel centre's surface point
    normal: np.ndarray  # (E, 3) float64 its unit normal
    size: np.ndarray  # (E,) float64 the texel's side in metres (its face's world-per-atlas scale)
    points: np.ndarray  # (E, M, 3) float32 the texel's jittered G-buffer points
    point_normals: np.ndarray  # (E, M, 3) float32 their geometric normals
    power: float  # Phi = sum A lum, luminance x m^2
    cluster: np.ndarray  # (E,) int64 each texel's cluster
    bounds: np.ndarray  # (C + 1,) int64 cluster c is emitters bounds[c]:bounds[c + 1]
    share: np.ndarray  # (C,) float64 each cluster's share of the power
    box: np.ndarray  # (C, 2, 3) float64 the bounding box of each cluster's points
    axis: np.ndarray  # (C, 3) float64 the mean of its points' normals (normalised)
    chord: np.ndarray  # (C,) float64 max |n - axis| over its points' normals

    def start(self) -> np.ndarray:
        """(C,) the CDF value where each cluster starts."""
        return np.concatenate([[0.0], self.cdf[self.bounds[1:-1] - 1]])


_CLUSTER_CELLS = 8  # octahedral cells per side for the emitters' clusters (<= 64 clusters: a uint64 mask)


def _normal_cells(normals: np.ndarray, cells: int) -> np.ndarray:
    """(n,) octahedral cell index (0 .. cells^2 - 1) of unit normals (n, 3)."""
    n = normals / np.maximum(np.abs(normals).sum(axis=1, keepdims=True), 1e-30)
    u, v = n[:, 0], n[:, 1]
    lower = n[:, 2] < 0
    u2 = np.where(lower, (1 - np.abs(v)) * np.sign(u + 1e-300), u)
    v2 = np.where(lower, (1 - np.abs(u)) * np.sign(v + 1e-300), v)
    cu = np.clip(((u2 + 1) * 0.5 * cells).astype(np.int64), 0, cells - 1)
    cv = np.clip(((v2 + 1) * 0.5 * cells).astype(np.int64), 0, cells - 1)
    return cu * cells + cv


def _morton(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Z-order index of texel coordinates (< 2^16): the bits of x and y interleaved."""
    def spread(v):
        v = v.astype(np.uint64) & np.uint64(0xFFFF)
        for shift, mask in ((8, 0x00FF00FF), (4, 0x0F0F0F0F), (2, 0x33333333), (1, 0x55555555)):
            v = (v | (v << np.uint64(shift))) & np.uint64(mask)
        return v
    return spread(x) | (spread(y) << np.uint64(1))


def _clip_polygons(poly: np.ndarray, count: np.ndarray, axis: int, keep_above: bool, bound: float):
    """Sutherland-Hodgman: clip convex polygons (n, K, 2) with ``count`` (n,) vertices to the half
    plane p[axis] >= bound (keep_above) or <= bound. Returns (poly (n, K', 2), count)."""
    n, k = poly.shape[:2]
    idx = np.arange(k)
    valid = idx[None, :] < count[:, None]
    nxt_i = np.where(idx[None, :] + 1 < count[:, None], idx[None, :] + 1, 0)
    cur = poly
    nxt = np.take_along_axis(poly, nxt_i[:, :, None], axis=1)
    dc = cur[:, :, axis] - bound
    dn = nxt[:, :, axis] - bound
    if not keep_above:
        dc, dn = -dc, -dn
    in_c, in_n = dc >= 0, dn >= 0
    denom = np.where(dc - dn == 0, 1.0, dc - dn)
    t = (dc / denom)[:, :, None]
    cross = cur + t * (nxt - cur)
    cand = np.stack([cur, cross], axis=2).reshape(n, 2 * k, 2)
    ok = np.stack([valid & in_c, valid & (in_c != in_n)], axis=2).reshape(n, 2 * k)
    order = np.argsort(~ok, axis=1, kind="stable")
    new_count = ok.sum(axis=1)
    width = max(int(new_count.max(initial=0)), 1)
    return np.take_along_axis(cand, order[:, :width, None], axis=1), new_count


def _polygon_area(poly: np.ndarray, count: np.ndarray) -> np.ndarray:
    """|area| of polygons (n, K, 2) with ``count`` (n,) vertices (shoelace)."""
    k = poly.shape[1]
    idx = np.arange(k)
    valid = idx[None, :] < count[:, None]
    nxt_i = np.where(idx[None, :] + 1 < count[:, None], idx[None, :] + 1, 0)
    nxt = np.take_along_axis(poly, nxt_i[:, :, None], axis=1)
    cross = poly[:, :, 0] * nxt[:, :, 1] - nxt[:, :, 0] * poly[:, :, 1]
    return 0.5 * np.abs(np.where(valid, cross, 0.0).sum(axis=1))


def triangle_square_areas(uv_texels: np.ndarray, texel_xy: np.ndarray) -> np.ndarray:
    """Area (texel^2) of each triangle (n, 3, 2), in texel units, inside the unit square whose
    lower corner is texel_xy (n, 2)."""
    poly = uv_texels.astype(np.float64) - texel_xy[:, None, :].astype(np.float64)
    count = np.full(len(poly), 3, dtype=np.int64)
    for axis, above, bound in ((0, True, 0.0), (0, False, 1.0), (1, True, 0.0), (1, False, 1.0)):
        poly, count = _clip_polygons(poly, count, axis, above, bound)
    return _polygon_area(poly, count)


def texel_areas(scene, atlas_uv: np.ndarray, face_chart: np.ndarray, resolution: int, texels: np.ndarray,
                wanted: np.ndarray) -> np.ndarray:
    """World area (m^2) of the surface under the squares of the texels ``texels[wanted]`` (flat atlas
    indices): every triangle of their charts clipped to each square. (len(wanted),) float64."""
    from viewer.bake.gbuffer import _candidates

    res = int(resolution)
    want = texels[wanted]
    slot = np.full(res * res, -1, dtype=np.int64)
    slot[want] = np.arange(len(want))
    uv_texels = atlas_uv.astype(np.float64) * float(res)
    # the triangles that can overlap these texels: those of the charts the texels belong to
    charts = np.unique(face_chart[_texel_faces(want, uv_texels, res)])
    faces = np.flatnonzero(np.isin(face_chart, charts))
    cand_t, cand_tri, _ = _candidates(uv_texels[faces], res, res)
    cand_tri = faces[cand_tri]
    keep = slot[cand_t] >= 0
    cand_t, cand_tri = cand_t[keep], cand_tri[keep]
    tri_uv = uv_texels[cand_tri]
    e1, e2 = tri_uv[:, 1] - tri_uv[:, 0], tri_uv[:, 2] - tri_uv[:, 0]
    uv_area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    xy = np.stack([cand_t % res, cand_t // res], axis=1)
    inside = np.zeros(len(cand_t))
    for a in range(0, len(cand_t), _CHUNK_RAYS):
        inside[a:a + _CHUNK_RAYS] = triangle_square_areas(tri_uv[a:a + _CHUNK_RAYS], xy[a:a + _CHUNK_RAYS])
    world = scene.face_areas.astype(np.float64)[cand_tri]
    area = np.where(uv_area > 1e-12, inside * world / np.maximum(uv_area, 1e-12), 0.0)
    return np.bincount(slot[cand_t], weights=area, minlength=len(want))


def _texel_faces(flat: np.ndarray, uv_texels: np.ndarray, res: int) -> np.ndarray:
    """Faces whose UV bounding box holds one of the texels ``flat``: a superset of the faces that
    overlap them (used to find their charts)."""
    lo = np.floor(uv_texels.min(axis=1)).astype(np.int64)
    hi = np.ceil(uv_texels.max(axis=1)).astype(np.int64)
    marked = np.zeros((res + 1, res + 1), dtype=np.int64)
    marked[flat // res + 1, flat % res + 1] = 1
    csum = marked.cumsum(0).cumsum(1)  # 2D prefix sums: any marked texel inside a face's box
    x0, y0 = np.clip(lo[:, 0], 0, res), np.clip(lo[:, 1], 0, res)
    x1, y1 = np.clip(hi[:, 0], 0, res), np.clip(hi[:, 1], 0, res)
    total = csum[y1, x1] - csum[y0, x1] - csum[y1, x0] + csum[y0, x0]
    return np.flatnonzero(total > 0)


def find_emitters(scene, atlas_uv: np.ndarray, face_chart: np.ndarray, resolution: int, g,
                  exitance: np.ndarray) -> Emitters | None:
    """The emitter texels of the exitance map (T, 3) (g.texels order); None where nothing emits."""
    lum = exitance.astype(np.float64) @ LUMINANCE
    wanted = np.flatnonzero(lum > 0)
    if not len(wanted):
        return None
    area = texel_areas(scene, atlas_uv, face_chart, resolution, g.texels, wanted)
    keep = area > 0
    wanted, area = wanted[keep], area[keep]
    if not len(wanted):
        return None
    normal = g.normal.reshape(-1, 3)[g.texels[wanted]].astype(np.float64)
    key = _normal_cells(normal, _CLUSTER_CELLS)
    flat = g.texels[wanted]
    order = np.lexsort((_morton(flat % resolution, flat // resolution), key))
    wanted, area, normal, key = wanted[order], area[order], normal[order], key[order]
    lum = lum[wanted]
    power = float(np.sum(area * lum))
    if not np.isfinite(power) or power <= 0:
        from viewer.errors import UserError

        raise UserError(f"scene {scene.name!r}: the emissive surfaces' total power ({power}) is not a finite "
                        "positive number (emission too large?)")
    cdf = np.cumsum(area * lum) / power
    cdf[-1] = 1.0
    guide = np.searchsorted(cdf, np.arange(4 * len(cdf)) / (4.0 * len(cdf)), side="right")
    _, bounds = np.unique(key, return_index=True)
    bounds = np.append(bounds, len(key)).astype(np.int64)
    cluster = np.repeat(np.arange(len(bounds) - 1), np.diff(bounds))
    points = np.ascontiguousarray(g.points[:, wanted].transpose(1, 0, 2))
    point_normals = np.ascontiguousarray(g.point_normals[:, wanted].transpose(1, 0, 2))
    c = len(bounds) - 1
    share = np.array([np.sum((area * lum)[bounds[i]:bounds[i + 1]]) for i in range(c)]) / power
    box = np.stack([np.stack([points[bounds[i]:bounds[i + 1]].reshape(-1, 3).min(axis=0),
                              points[bounds[i]:bounds[i + 1]].reshape(-1, 3).max(axis=0)]) for i in range(c)])
    axis, chord = np.zeros((c, 3)), np.zeros(c)
    for i in range(c):
        pn = point_normals[bounds[i]:bounds[i + 1]].reshape(-1, 3).astype(np.float64)
        mean = pn.sum(axis=0)
        axis[i] = mean / max(np.linalg.norm(mean), 1e-30)
        chord[i] = np.linalg.norm(pn - axis[i], axis=1).max()
    centre = g.position.reshape(-1, 3)[g.texels[wanted]].astype(np.float64)
    size = texel_sizes(scene, atlas_uv, resolution, g.face.reshape(-1)[g.texels[wanted]])
    return Emitters(index=wanted, exitance=exitance[wanted].astype(np.float64), area=area, lum=lum, cdf=cdf,
                    table=guide.astype(np.int64), centre=centre, normal=normal, size=size, points=points,
                    point_normals=point_normals, power=power, cluster=cluster, bounds=bounds, share=share,
                    box=box.astype(np.float64), axis=axis, chord=chord)


def visible_clusters(emitters: Emitters, centre: np.ndarray, normal: np.ndarray, margin: np.ndarray):
    """Which emitter clusters each receiver may see, conservatively: some point of the cluster's box in
    front of the receiver's plane, and the receiver in front of some point of the cluster (its axis and
    chord bound every normal in it), both within ``margin`` (n,) metres (the spread of the receiver's
    ray origins). Returns (mask (n,) uint64, bit c for cluster c; the visible clusters' power share (n,))."""
    n = len(centre)
    mask = np.zeros(n, dtype=np.uint64)
    share = np.zeros(n)
    plane = np.einsum("ij,ij->i", normal, centre)
    for c in range(len(emitters.share)):
        lo, hi = emitters.box[c]
        # max over the box's corners of n . corner, and of |centre - corner|: separable per axis
        in_front = np.maximum(normal * lo, normal * hi).sum(axis=1) - plane > -margin
        a = emitters.axis[c]
        far = np.sqrt(np.maximum((centre - lo) ** 2, (centre - hi) ** 2).sum(axis=1))
        facing = centre @ a - np.minimum(a * lo, a * hi).sum() + margin + emitters.chord[c] * (far + margin) > 0
        vis = in_front & facing
        mask |= vis.astype(np.uint64) << np.uint64(c)
        share += vis * emitters.share[c]
    return mask, share


def _uniform(index: np.ndarray, seed: int, stream: int) -> np.ndarray:
    """Uniform numbers in [0, 1), one per integer ``index`` (n,): splitmix64 of (seed, stream, index),
    so a sample's numbers do not depend on how the work is cut into chunks."""
    with np.errstate(over="ignore"):
        z = (index.astype(np.uint64) + np.uint64((seed * 4 + stream) & 0xFFFFFFFF) * np.uint64(1 << 40)) \
            * np.uint64(0x9E3779B97F4A7C15)
        z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
        z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
        z = z ^ (z >> np.uint64(31))
    return (z >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


def _lookup(emitters: Emitters, u: np.ndarray) -> np.ndarray:
    """The emitter whose CDF interval holds u (n,) in [0, 1): the guide table, then a few steps."""
    g = len(emitters.table)
    e = emitters.table[np.minimum((u * g).astype(np.int64), g - 1)]
    last = len(emitters.cdf) - 1
    for _ in range(4):
        step = np.flatnonzero((emitters.cdf[np.minimum(e, last)] <= u) & (e < last))
        if not len(step):
            return np.minimum(e, last)
        e[step] += 1
    rest = np.flatnonzero(emitters.cdf[np.minimum(e, last)] <= u)
    e[rest] = np.searchsorted(emitters.cdf, u[rest], side="right")
    return np.minimum(e, last)


def texel_sizes(scene, atlas_uv: np.ndarray, resolution: int, faces: np.ndarray) -> np.ndarray:
    """(n,) float64 metres per texel side on each of ``faces``: sqrt(world area / atlas area in texels)."""
    uv = atlas_uv[faces].astype(np.float64) * float(resolution)
    e1, e2 = uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]
    uv_area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    return np.sqrt(scene.face_areas.astype(np.float64)[faces] / np.maximum(uv_area, 1e-12))


def light_share(px: np.ndarray, nx: np.ndarray, sx: np.ndarray, py: np.ndarray, ny: np.ndarray, sy: np.ndarray,
                density: np.ndarray, gather_rays: int, light_samples: int) -> np.ndarray:
    """The light samples' MIS weight w_l(x, t) for receiver texels at px (n, 3) with normals nx and
    sizes sx (n,) (metres) and emitter texels at py, ny, sy with area densities p_A ``density``
    (n,); the gather's weight is 1 - w_l. The balance heuristic S p_l / (M p_b + S p_l), p_b =
    cos_x / pi per solid angle, p_l = p_A r^2 / cos_y, tapered by q^2 / (q^2 + NEAR^2), q = r / (sx + sy):
    within a few texels the light samples' points (a fixed quadrature of each emitter texel) cannot
    resolve the 1 / r^2 of the near field, and texel centres on a chart's edge lie in the plane of the
    face beside them (cos_y = 0), so near pairs are left to the gather, which sees them well."""
    if light_samples <= 0:
        return np.zeros(len(px))
    d = py - px
    r2 = np.maximum(np.einsum("ij,ij->i", d, d), 1e-30)
    w = d / np.sqrt(r2)[:, None]
    cos_x = np.maximum(np.einsum("ij,ij->i", nx, w), _COS_MIN)
    cos_y = np.maximum(-np.einsum("ij,ij->i", ny, w), _COS_MIN)
    p_b = float(gather_rays) * cos_x / np.pi
    p_l = float(light_samples) * density * r2 / cos_y
    q2 = r2 / (sx + sy) ** 2
    return p_l / (p_b + p_l) * (q2 / (q2 + constants.EMISSION_NEAR_TEXELS ** 2))


def gathered(operator, emitters: Emitters, column_emitter: np.ndarray, centre: np.ndarray, normal: np.ndarray,
             size: np.ndarray, visible: tuple, gather_rays: int, light_samples: int) -> np.ndarray:
    """The gather's part of G_emit: sum over x's hits of (1/M) w_b(x, t) M_e(t), i.e. (T o W_b) @ M_e.
    operator: CSR (T, T) in the tracer's row order; column_emitter (T,) each row's emitter index or
    -1; centre, normal (T, 3), size (T,) each row's texel centre, normal and side; visible: each
    row's (cluster mask, visible power share), visible_clusters. (T, 3) float64."""
    t = operator.shape[0]
    out = np.zeros((t, 3))
    mask, share = visible
    indptr, indices, data = operator.indptr, operator.indices, operator.data
    step = max(1, _CHUNK_RAYS // max(1, int(gather_rays)))
    for a in range(0, t, step):
        b = min(t, a + step)
        lo, hi = int(indptr[a]), int(indptr[b])
        e = column_emitter[indices[lo:hi]]
        hit = np.flatnonzero(e >= 0)
        if not len(hit):
            continue
        rows = np.repeat(np.arange(a, b), np.diff(indptr[a:b + 1]))[hit]
        e = e[hit]
        w = np.ones(len(e))
        drawn = ((mask[rows] >> emitters.cluster[e].astype(np.uint64)) & np.uint64(1)).astype(bool)
        sel = np.flatnonzero(drawn)  # pairs the light samples can draw too: the two share them
        if len(sel):
            r, es = rows[sel], e[sel]
            density = emitters.lum[es] / (emitters.power * share[r])
            w[sel] -= light_share(centre[r], normal[r], size[r], emitters.centre[es], emitters.normal[es],
                                  emitters.size[es], density, gather_rays, light_samples)
        value = data[lo:hi][hit].astype(np.float64) * w
        for c in range(3):
            out[a:b, c] += np.bincount(rows - a, weights=value * emitters.exitance[e, c], minlength=b - a)
    return out


def sampled(tracer, emitters: Emitters, receivers: np.ndarray, centre: np.ndarray, normal: np.ndarray,
            size: np.ndarray, visible: tuple, gather_rays: int, light_samples: int, offset: float, progress=None):
    """Next-event estimation: the light samples' part of G_emit for the rows ``receivers`` (in the
    tracer's row order; tracer.origins holds their jittered, offset points). centre, normal (T, 3)
    each row's texel centre and shading normal (the gather's hemisphere); visible: each row's
    (cluster mask, visible power share), visible_clusters. Returns ((T, 3) float64, rays traced).

    Sample k of S of texel x: u = (k + xi) / S (one point in each of S strata of the power) scaled to
    x's visible share, through the clusters x may see and the power CDF to an emitter texel (p_A = lum /
    (Phi share_x)), one of its jittered points by a second uniform number, the ray from x's jittered
    point (k + o_x) mod M. The numbers are hashes of (seed, texel, k) (_uniform): the same for any
    chunking, independent between samples (one rotation per texel for all strata would put every
    sample at the same place in its stratum, and the strata are bands of atlas rows). The setup of a
    chunk of rays runs while the helper processes trace the one before."""
    t = len(centre)
    out = np.zeros((t, 3))
    s_count = int(light_samples)
    mask, share = visible
    skipped = len(receivers)
    receivers = receivers[share[receivers] > 0]  # the others can see no emitter
    if progress is not None:
        progress(skipped - len(receivers))
    if s_count <= 0 or not len(receivers):
        if progress is not None:
            progress(len(receivers))
        return out, 0
    origins = tracer.origins  # (T, M, 3) float32
    m_origin = origins.shape[1]
    m_points = emitters.points.shape[1]
    seed = constants.JITTER_SEED + 2
    first_origin = np.random.default_rng(seed).integers(0, m_origin, size=t)
    points = emitters.points.reshape(-1, 3)
    point_normals = emitters.point_normals.reshape(-1, 3)
    clusters = len(emitters.share)
    start = emitters.start()
    bits = np.uint64(1) << np.arange(clusters, dtype=np.uint64)
    step = max(1, _CHUNK_RAYS // s_count)
    k_all = np.arange(s_count)

    normal32 = normal.astype(np.float32)

    def setup(a):
        r = receivers[a:a + step]
        n_r = len(r)

        def rep(v):  # per receiver -> per candidate (S consecutive candidates per receiver)
            return np.repeat(v, s_count, axis=0)

        k = np.tile(k_all, n_r)
        sample = rep(r) * s_count + k  # a number for each (texel, k)
        u = (k + _uniform(sample, seed, 0)) * rep(share[r] / s_count)  # in [0, x's visible share)
        if clusters == 1:
            c = np.zeros(len(u), dtype=np.int64)
            g_u = u
        else:  # the visible clusters' shares laid end to end: which one, and where in it
            vis_share = ((mask[r][:, None] & bits[None, :]) > 0) * emitters.share[None, :]  # (n_r, C)
            before = rep(np.cumsum(vis_share, axis=1) - vis_share)  # (n, C) the share before each cluster
            c = np.maximum((before <= u[:, None]).sum(axis=1) - 1, 0)
            # the last cluster that starts at or below u; an invisible one starts where the next does
            # and is passed over, because the next one starts there too and comes later
            g_u = start[c] + (u - np.take_along_axis(before, c[:, None], axis=1)[:, 0])
        e = _lookup(emitters, np.clip(g_u, 0.0, np.nextafter(1.0, 0.0)))
        e = np.clip(e, emitters.bounds[c], emitters.bounds[c + 1] - 1)
        j = np.minimum((_uniform(sample, seed, 1) * m_points).astype(np.int64), m_points - 1)
        flat = e * m_points + j
        y, ny = points[flat], point_normals[flat]
        slot = (rep(first_origin[r]) + k) % m_origin
        o = origins[r].reshape(-1, 3)[np.arange(len(k)) // s_count * m_origin + slot]
        d = y - o
        cx = np.einsum("ij,ij->i", rep(normal32[r]), d)
        cy = -np.einsum("ij,ij->i", ny, d)
        ok = np.flatnonzero((cx > 0) & (cy > 0))
        x, e, d, o, ny = r[ok // s_count], e[ok], d[ok], o[ok], ny[ok]
        r2 = np.einsum("ij,ij->i", d, d).astype(np.float64)
        cos_cos = cx[ok].astype(np.float64) * cy[ok] / r2  # cos_x cos_y (d.d = r^2)
        density = emitters.lum[e] / (emitters.power * share[x])
        weight = light_share(centre[x], normal[x], size[x], emitters.centre[e], emitters.normal[e],
                             emitters.size[e], density, gather_rays, s_count)
        value = weight * cos_cos / (r2 * np.pi * density * s_count)
        # the segment ends `offset` in front of the emitter's surface: the emitter itself never occludes
        seg = d + ny * np.float32(offset)
        length = np.sqrt(np.einsum("ij,ij->i", seg, seg))
        direction = seg / np.maximum(length, np.float32(1e-30))[:, None]
        return (x, e, value), (o, direction, length), n_r

    def add(x, e, value, blocked):
        free = ~blocked
        x, e, value = x[free], e[free], value[free]
        if not len(x):
            return
        lo, hi = int(x.min()), int(x.max()) + 1  # a chunk's receivers are a run of rows
        for c in range(3):
            out[lo:hi, c] += np.bincount(x - lo, weights=value * emitters.exitance[e, c], minlength=hi - lo)

    traced = 0
    pending = None  # (found, handle, receivers done): batches left uncollected by an error are freed by the pool
    for a in range(0, len(receivers), step):
        found, rays, done = setup(a)
        handle = tracer.submit_segments(*rays)  # traced by the helpers while the next chunk is set up
        traced += len(rays[0])
        if pending is not None:
            add(*pending[0], tracer.collect_segments(pending[1]))
            if progress is not None:
                progress(pending[2])
        pending = (found, handle, done)
    if pending is not None:
        add(*pending[0], tracer.collect_segments(pending[1]))
        if progress is not None:
            progress(pending[2])
    return out, traced


def emission(tracer, gather, emitters: Emitters, scene, atlas_uv: np.ndarray, g, order: np.ndarray,
             normal_sorted: np.ndarray, gather_rays: int, light_samples: int, offset: float,
             progress=None) -> tuple[np.ndarray, dict]:
    """G_emit (T, 3) float32 in the tracer's row order: the gather's MIS-weighted part plus the light
    samples', texels inside geometry filled like their bounce light. gather: bounce.Gather; order:
    the g.texels index of each row."""
    t0 = time.perf_counter()
    t = len(order)
    rank = np.empty(t, dtype=np.int64)
    rank[order] = np.arange(t)
    column_emitter = np.full(t, -1, dtype=np.int64)
    column_emitter[rank[emitters.index]] = np.arange(len(emitters.index))
    centre = g.position.reshape(-1, 3)[g.texels[order]].astype(np.float64)
    normal = normal_sorted.astype(np.float64)
    size = texel_sizes(scene, atlas_uv, g.mask.shape[0], g.face.reshape(-1)[g.texels[order]])
    # the receivers' ray origins lie within about a texel of the centre (and `offset` off the surface)
    visible = visible_clusters(emitters, centre, normal, 2.0 * size + offset)
    part_b = gathered(gather.operator, emitters, column_emitter, centre, normal, size, visible, gather_rays,
                      light_samples)
    gather_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    receivers = np.flatnonzero(~gather.invalid)
    rays0, embree0 = tracer.rays, tracer.embree_s
    part_l, traced = sampled(tracer, emitters, receivers, centre, normal, size, visible, gather_rays, light_samples,
                             offset, progress)
    total = (part_b + part_l)[gather.fill].astype(np.float32)
    info = {"light_samples": int(light_samples), "emitter_texels": int(len(emitters.index)),
            "emitter_clusters": int(len(emitters.share)),
            "emitter_area_m2": float(emitters.area.sum()),
            "flux": [float(v) for v in (emitters.area[:, None] * emitters.exitance).sum(axis=0)],
            "light_rays": int(traced),
            "light_s": time.perf_counter() - t0, "light_embree_s": tracer.embree_s - embree0,
            "gathered_s": gather_s,
            "mis": "balance heuristic from the texel centres, near pairs to the gather (EMISSION_NEAR_TEXELS)"}
    tracer.rays, tracer.embree_s = rays0, embree0
    return total, info
