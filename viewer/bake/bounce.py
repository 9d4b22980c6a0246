"""Bounce light (diffuse global illumination) of the bake: a sparse gather operator iterated
over the DCT coefficient layers of the direct light.

Lambertian transport: the irradiance at x from the surfaces it sees is
E_ind(x) = integral L_o(y) cos(theta) d omega with L_o(y) = rho(y) E(y) / pi. With M cosine-
weighted directions (pdf cos(theta) / pi) that is E_ind(x) ~ (1/M) sum_j rho(y_j) E(y_j), so

    T[x, y] = (how many of x's M gather rays first hit texel y) / M,  applied to rho * E.

Rays that miss add nothing (the sky is already in the direct term); rays that hit a back face
add nothing and count toward the texel's back-face share: a texel with more than
BACKFACE_INVALID of its rays on back faces is inside geometry (under a wall's foot) and takes
its bounce light from the nearest valid texel of its own chart (as ands/lightmapper and Bakery
do). Emission (an exitance M_e per texel, display units) gives G_emit(x) = (1/M) sum_j M_e(y_j) on
the same rays, i.e. T @ M_e, combined with light samples toward the emitters by multiple
importance sampling (viewer/bake/emission.py): a constant part of the direct term that bounces
with the rest.

The gather rays are the sky rays (SKY_RAYS per texel, a Halton set mapped to the cosine-weighted
hemisphere, turned per texel by sky_frames, leaving from the texel's jittered, offset points),
traced as closest-hit rays where bounce light or emission is wanted: a miss is sky (V_sky, the
same as the occlusion rays would give), a hit is a row of T; the tracing processes turn each hit
into its texel (raytrace.gather_free_count). One set of rays instead of two: measured on
thesis-room at 1024^2, a separate in-process gather from the texel centres took 22.7 s, the
merged one 4.8 s (the sky term alone, occlusion rays: 2.5 s).

E = E0 + sum_{b=1..B} T^b (rho E0). T is linear in space and the DCT along time is linear, so
the bounces run on the first K_B coefficient layers of E0 (viewer/signal/dct.py basis) instead of
the N samples; the indirect light is then blurred within charts (it is smooth in space) and
added back to each sample.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse

from viewer import constants
from viewer.bake.raytrace import window_offsets


@dataclass
class Gather:
    """The traced gather: the operator and what came with it, in the tracer's row order."""

    operator: scipy.sparse.csr_matrix  # (T, T) float32, T[x, y] = hits of x's rays in y / M
    emission: np.ndarray  # (T, 3) float32 G_emit (zeros until emission.py fills it, and where nothing emits)
    backface: np.ndarray  # (T,) float32 share of each texel's rays that hit a back face
    invalid: np.ndarray  # (T,) bool: inside geometry
    fill: np.ndarray  # (T,) int64: the texel whose bounce light each texel uses (itself if valid)
    rays: int = 0
    embree_s: float = 0.0
    seconds: float = 0.0
    notes: list = field(default_factory=list)


def fill_from_chart(valid: np.ndarray, xy: np.ndarray, chart: np.ndarray) -> np.ndarray:
    """(T,) index of the nearest valid texel of the same chart for every texel (itself where valid;
    itself too where its chart has no valid texel). Nearest in the atlas (Euclidean, in texels); of
    equally near ones, the first in the atlas's row order (the lowest y, then the lowest x).
    xy (T, 2) int texel coordinates (x, y), every texel once; chart (T,) int.

    Only a valid texel with a 4-neighbour that is not a valid texel of its chart can be the nearest
    (or an equally near) one to any texel: the step from a valid texel v toward a texel q along the
    larger of |dx|, |dy| lands nearer to q, so were that neighbour valid, v would not be nearest. A
    KD-tree of those border texels (each chart moved along x by its number times four atlas
    widths, so that any texel of the own chart is nearer than any of another) finds the nearest
    few; their integer squared distances and atlas indices settle ties exactly (more are asked for
    where all that were found tie)."""
    return _fill(valid, xy[:, 0].astype(np.int64), xy[:, 1].astype(np.int64), chart)


def _fill(valid: np.ndarray, x: np.ndarray, y: np.ndarray, chart: np.ndarray) -> np.ndarray:
    """fill_from_chart with the texel coordinates apart: x, y (T,) int64."""
    from scipy.spatial import cKDTree

    t = len(valid)
    fill = np.arange(t, dtype=np.int64)
    bad = np.flatnonzero(~valid)
    if not len(bad) or not valid.any():
        return fill
    from viewer.bake.kernels import border_texels

    c = np.asarray(chart, dtype=np.int64)
    w = int(x.max()) + 1
    code = np.zeros((int(y.max()) + 3, w + 2), dtype=np.int32)  # chart + 1 of each valid texel, padded
    cand = np.empty(t, dtype=np.int64)
    cand = cand[:border_texels(x, y, c, valid, code, cand)]
    big = 4.0 * float(max(x.max(), y.max()) + 1)

    def points(i):
        return np.column_stack([x[i] + c[i] * big, y[i]]).astype(np.float64)

    tree = cKDTree(points(cand))
    todo = bad
    k = min(4, len(cand))
    while len(todo):
        _, near = tree.query(points(todo), k=k)
        near = cand[near.reshape(len(todo), k)]
        d2 = (x[near] - x[todo, None]) ** 2 + (y[near] - y[todo, None]) ** 2
        d2[c[near] != c[todo, None]] = np.iinfo(np.int64).max  # another chart: not a candidate
        best = d2.min(axis=1)
        tied = d2 == best[:, None]
        pick = np.where(tied, y[near] * w + x[near], np.iinfo(np.int64).max).argmin(axis=1)
        src = near[np.arange(len(todo)), pick]
        found = best < np.iinfo(np.int64).max
        # all k found tie: more may tie beyond them (unless every candidate has been seen)
        more = found & tied[:, -1] & (k < len(cand))
        done = found & ~more
        fill[todo[done]] = src[done]
        todo = todo[more]
        k = min(2 * k, len(cand))
    return fill


def gather_tables(scene, atlas_uv: np.ndarray, resolution: int, row_of_texel: np.ndarray, rays: int) -> dict:
    """What the tracing processes need to turn a hit into an atlas texel (raytrace.gather_free_count):
    per face the affine map barycentrics (u, v) -> atlas texel coordinates and the double-sided
    twins (face_twins); and the row of every atlas texel's nearest covered texel (build_operator
    turns the hit texels into rows with it; the straddlers' slots are found through it). No
    per-face emission ("face_emit" is None): the operator's columns name the hit texels, and emission.py weighs the
    emitter texels among them. resolve_tables adds what takes hits on straddling texels to the
    hit's side."""
    uvt = atlas_uv.astype(np.float64) * float(resolution)  # (F, 3, 2)
    e1, e2 = uvt[:, 1] - uvt[:, 0], uvt[:, 2] - uvt[:, 0]
    face_uv = np.stack([uvt[:, 0, 0], e1[:, 0], e2[:, 0], uvt[:, 0, 1], e1[:, 1], e2[:, 1]], axis=1)
    return {"face_uv": face_uv.astype(np.float32), "row_of_texel": row_of_texel.astype(np.int32),
            "face_emit": None, "face_twin": face_twins(scene), "rays": int(rays)}


def face_charts(face_chart: np.ndarray, twin: np.ndarray | None) -> np.ndarray:
    """(F, 2) int32: each face's chart and the chart of its double-sided twin (face_twins; its own
    where it has none): a segment above a chart passes through the faces of either."""
    own = np.asarray(face_chart, dtype=np.int32)
    other = own.copy()
    if twin is not None:
        has = twin >= 0
        other[has] = own[twin[has]]
    return np.ascontiguousarray(np.stack([own, other], axis=1))


def face_twins(scene) -> np.ndarray | None:
    """(F,) int32: for the triangles of double-sided materials, the back copy lying on the same
    corners (SceneBuilder: corners (a, c, b) for (a, b, c)) and the other way round; -1 elsewhere.
    None where the scene has no double-sided material. A gather ray that hits the back of one of
    the pair has hit the front of the other (barycentrics u, v swapped)."""
    double = np.asarray([m.double_sided for m in scene.materials], dtype=bool)
    if not double.any():
        return None
    faces = np.flatnonzero(double[scene.face_material])
    tri = np.ascontiguousarray(scene.triangles[faces], dtype=np.float32)  # (D, 3, 3)
    twin = np.full(len(scene.faces), -1, dtype=np.int32)
    key = {tri[i].tobytes(): faces[i] for i in range(len(faces))}
    swapped = np.ascontiguousarray(tri[:, [0, 2, 1]])
    for i in range(len(faces)):
        j = key.get(swapped[i].tobytes())
        if j is not None and j != faces[i]:
            twin[faces[i]] = j
    return twin if (twin >= 0).any() else None


def build_operator(result: dict, rays: int, texels: np.ndarray, chart: np.ndarray, resolution: int,
                   row_of_texel: np.ndarray) -> Gather:
    """The gather's operator from the traced hits (TracePool.gather_result: hits (M, T), ray k of
    texel i at hits[k, i], the atlas texel it hit or -1), in the tracer's row order. texels (T,)
    flat atlas index of each row; chart (T,) its chart; row_of_texel (H*W,) the row of each atlas
    texel's nearest covered texel (gather_tables). A row's entries are its front hits in ray
    order, as rows; rows of texels inside geometry are left empty. The CSR arrays are filled by
    compiled loops (kernels.counts_per_row, csr_rows, to_rows) on threads, a share of the rows each,
    while this thread finds the fill."""
    from concurrent.futures import ThreadPoolExecutor

    from viewer.bake import kernels
    from viewer.threads import cores

    t0 = time.perf_counter()
    hits, back = np.ascontiguousarray(result["hits"], dtype=np.int32), result["back"]
    t = hits.shape[1]
    backface = back.astype(np.float32) / np.float32(rays)
    invalid = backface > constants.BACKFACE_INVALID
    keep_row = ~invalid  # rows of texels inside geometry are dropped (their light comes from `fill`)
    res = int(resolution)
    texels = np.asarray(texels, dtype=np.int64)
    parts = max(1, min(cores(), t // 65536))
    bounds = np.linspace(0, t, parts + 1).astype(np.int64)
    with ThreadPoolExecutor(parts) as pool:
        if "fronts" in result:  # counted as they were traced
            counts = np.where(keep_row, result["fronts"], 0)
        else:
            counts = np.empty(t, dtype=np.int64)
            for job in [pool.submit(kernels.counts_per_row, hits, keep_row, counts, bounds[i], bounds[i + 1])
                        for i in range(parts)]:
                job.result()
        indptr = np.zeros(t + 1, dtype=np.int64)
        np.cumsum(counts, out=indptr[1:])
        indices = np.empty(int(indptr[-1]) + 1, dtype=np.int32)  # and a scratch slot (csr_rows)
        table = np.ascontiguousarray(row_of_texel, dtype=np.int32)
        data = np.empty(len(indices) - 1, dtype=np.float32)

        def share(i):
            kernels.csr_rows(hits, keep_row, indptr, indices, bounds[i], bounds[i + 1])
            a, b = indptr[bounds[i]], indptr[bounds[i + 1]]
            kernels.to_rows(indices, table, a, b)
            kernels.set_all(data, np.float32(1.0 / rays), a, b)

        jobs = [pool.submit(share, i) for i in range(parts)]
        fill = _fill(keep_row, texels % res, texels // res, chart)
        for job in jobs:
            job.result()
    indices = indices[:-1]
    if indptr[-1] < np.iinfo(np.int32).max:
        indptr = indptr.astype(np.int32)
    op = scipy.sparse.csr_matrix((data, indices, indptr), shape=(t, t))
    if "emit" in result:
        emission = (result["emit"] / np.float32(rays)).astype(np.float32)[fill]
    else:
        emission = np.zeros((t, 3), dtype=np.float32)
    return Gather(operator=op, emission=emission, backface=backface, invalid=invalid, fill=fill,
                  rays=t * rays, seconds=time.perf_counter() - t0)


def _csr_kernel():
    """scipy's own CSR x dense kernel (``csr_matvecs``: Y += A X over a block of rows, the GIL released),
    or None where this scipy lacks it. A row block's product through it is the same sums in the same
    order as ``A @ X``, without the copy of the block's rows that slicing makes nor a result to copy
    (together about 0.8 GB at 1024^2, the bake's peak)."""
    try:
        from scipy.sparse import _sparsetools
    except ImportError:
        return None
    return getattr(_sparsetools, "csr_matvecs", None)


def bounce_coefficients(gather: Gather, c0: np.ndarray, albedo: np.ndarray, bounces: int, progress=None):
    """X_1 = T (rho C0), X_{b+1} = T (rho X_b); returns (sum_b X_b, [X_b DC energy per bounce], C0's DC
    energy).

    c0 (T, 3, K) float32 coefficient layers of E0; pass it without keeping a reference (it is let go
    after the first bounce, so that three arrays of its size are held, not four); albedo (T, 3)."""
    from concurrent.futures import ThreadPoolExecutor

    from viewer.threads import cores

    t, c, k = c0.shape
    rho = albedo.astype(np.float32)[:, :, None]
    direct_energy = float(c0[:, :, 0].sum(dtype=np.float64))
    total = np.zeros_like(c0)
    scaled = np.empty((t, c, k), np.float32)  # rho X_b, C-ordered: the product reads it as (T, 3 K)
    np.multiply(rho, c0, out=scaled)
    del c0
    x = np.empty((t, c, k), np.float32)  # X_b, C-ordered: the product writes it as (T, 3 K)
    energy = []
    # scipy's sparse product releases the GIL: row blocks of T on threads (measured 1.65x on 2 cores)
    parts = max(1, min(cores(), t // 4096))
    bounds = np.linspace(0, t, parts + 1).astype(int)
    pool = ThreadPoolExecutor(parts) if parts > 1 else None
    kernel = _csr_kernel()
    blocks = [] if kernel is not None or parts == 1 else [gather.operator[a:b] for a, b in zip(bounds[:-1], bounds[1:])]

    def apply(source, out):
        """out = T @ source, (t, c k) float32, written in place."""
        if kernel is not None:  # scipy's CSR kernel on each block's rows: no copy of the operator or the result
            op, width, flat_in, flat_out = gather.operator, source.shape[1], source.reshape(-1), out.reshape(-1)
            out[...] = 0.0  # the kernel adds into its output

            def one(i):
                a, b = bounds[i], bounds[i + 1]
                kernel(int(b - a), op.shape[1], width, op.indptr[a:b + 1], op.indices, op.data, flat_in,
                       flat_out[a * width:b * width])
        elif pool is None:
            out[...] = gather.operator @ source
            return out
        else:
            def one(i):
                out[bounds[i]:bounds[i + 1]] = blocks[i] @ source

        if pool is None:
            one(0)
        else:
            list(pool.map(one, range(parts)))
        return out

    try:
        for b in range(bounces):
            if b > 0:
                np.multiply(rho, x, out=scaled)
            apply(scaled.reshape(t, c * k), x.reshape(t, c * k))  # views: both are C-ordered
            if gather.invalid.any():  # texels inside geometry take the light of a valid texel of their chart
                bad = np.flatnonzero(gather.invalid)
                x[bad] = x[gather.fill[bad]]
            total += x
            energy.append(float(x[:, :, 0].sum(dtype=np.float64)))
            if progress is not None:
                progress(1)
    finally:
        if pool is not None:
            pool.shutdown()
    return total, energy, direct_energy


@dataclass
class TexelLinks:
    """Where geometry stands on a chart, seen at texel scale (texel_links), in g.texels order."""

    centre: np.ndarray  # (T, 3) float32 each texel's centre point, inset and offset as the ray origins
    chart: np.ndarray  # (T,) int64
    straddle: np.ndarray  # (T,) bool: a jittered point is behind geometry seen from the centre
    open_x: np.ndarray  # (H, W) bool: the link between texel (y, x) and (y, x + 1) is open
    open_y: np.ndarray  # (H, W) bool: the link between texel (y, x) and (y + 1, x) is open
    closed_links: int = 0
    rays: int = 0
    seconds: float = 0.0


def texel_links(tracer, g, charts: np.ndarray, face_normals: np.ndarray, triangles: np.ndarray,
                offset: float, resolution: int) -> TexelLinks:
    """Trace, just above the surface, the segment from every covered texel's centre to each of its
    jittered points (one blocked: the texel straddles a wall standing on its chart, its points lie
    on both sides) and the links to its right and lower neighbours of the same chart (the segment
    between the two centres; blocked: a wall stands between them). Blocked means: a face of
    another chart is in the way (raytrace.segments_blocked). The centre moves ``offset`` toward its
    triangle's centroid, then along its face normal, as the jittered points do (rasterize).
    charts (F, 2): face_charts."""
    from viewer.bake.raytrace import segments_blocked

    t0 = time.perf_counter()
    res = int(resolution)
    texels = g.texels
    t, m = len(texels), g.points.shape[0]
    face = g.face.reshape(-1)[texels]
    chart = charts[face, 0].astype(np.int64)
    centre = g.position.reshape(-1, 3)[texels].astype(np.float64)
    to_centroid = np.asarray(triangles, dtype=np.float64).mean(axis=1)[face] - centre
    length = np.sqrt(np.einsum("ij,ij->i", to_centroid, to_centroid))[:, None]
    centre += to_centroid * (np.minimum(offset, 0.5 * length) / np.maximum(length, 1e-30))
    centre += face_normals[face] * offset
    centre = centre.astype(np.float32)
    straddle = np.zeros(t, dtype=bool)
    lift = np.float32(offset)
    for j in range(m):
        straddle |= segments_blocked(tracer, centre, g.points[j] + g.point_normals[j] * lift, chart, charts)
    rays = m * t
    row = np.full(res * res, -1, dtype=np.int64)
    row[texels] = np.arange(t)
    opened, closed = [], 0
    for step, edge in ((1, texels % res < res - 1), (res, texels // res < res - 1)):
        nb = np.full(t, -1, dtype=np.int64)
        nb[edge] = row[texels[edge] + step]
        pair = np.flatnonzero(nb >= 0)
        pair = pair[chart[nb[pair]] == chart[pair]]
        blocked = segments_blocked(tracer, centre[pair], centre[nb[pair]], chart[pair], charts)
        rays += len(pair)
        closed += int(blocked.sum())
        image = np.zeros(res * res, dtype=bool)
        image[texels[pair[~blocked]]] = True
        opened.append(image.reshape(res, res))
    return TexelLinks(centre=centre, chart=chart, straddle=straddle, open_x=opened[0], open_y=opened[1],
                      closed_links=closed, rays=rays, seconds=time.perf_counter() - t0)


def resolve_tables(links: TexelLinks, g, rank: np.ndarray, resolution: int, charts: np.ndarray,
                   offset: float, row_of_texel: np.ndarray | None = None) -> dict:
    """What the tracing processes need to take a gather hit on a straddling texel from a texel on
    the hit's side of the wall instead (raytrace.resolve_straddling), in the tracer's row order
    (rank: g.texels index -> row): "resolve" (T,) int32 index into the tables below or -1 (not
    straddling); per straddling texel "resolve_texel" its flat atlas index and "resolve_cand" the
    rows of the texels of its window (STRADDLE_WINDOW, window_offsets order) of the same chart
    that do not straddle (-1 elsewhere); "centre" (T, 3) every row's centre point; "face_charts"
    (charts, face_charts) and "offset" (1,) the ray offset; with ``row_of_texel`` (H*W,) (gather_tables)
    also "straddle_bits", one bit per atlas texel (np.packbits, little bit order): its nearest
    covered texel straddles (the tracing loop's test of its front hits, kernels.gather_block: 128 KB
    at 1024^2, where a table of rows would be 4 MB). Empty where no texel straddles."""
    res = int(resolution)
    texels = g.texels
    t = len(texels)
    s = np.flatnonzero(links.straddle)
    if not len(s):
        return {}
    index = np.full(res * res, -1, dtype=np.int64)
    index[texels] = np.arange(t)
    offs = window_offsets(constants.STRADDLE_WINDOW)
    sy, sx = texels[s] // res, texels[s] % res
    ny, nx = sy[:, None] + offs[None, :, 0], sx[:, None] + offs[None, :, 1]
    inside = (ny >= 0) & (ny < res) & (nx >= 0) & (nx < res)
    nb = np.where(inside, index[np.clip(ny, 0, res - 1) * res + np.clip(nx, 0, res - 1)], -1)
    ok = (nb >= 0) & (links.chart[np.maximum(nb, 0)] == links.chart[s][:, None]) & ~links.straddle[np.maximum(nb, 0)]
    cand = np.where(ok, rank[np.maximum(nb, 0)], -1).astype(np.int32)
    resolve = np.full(t, -1, dtype=np.int32)
    resolve[rank[s]] = np.arange(len(s), dtype=np.int32)
    centre = np.empty_like(links.centre)
    centre[rank] = links.centre
    out = {"resolve": resolve, "resolve_cand": cand.reshape(len(s), len(offs)),
           "resolve_texel": texels[s].astype(np.int32), "centre": centre,
           "face_charts": np.ascontiguousarray(charts, dtype=np.int32), "offset": np.array([offset], dtype=np.float32)}
    if row_of_texel is not None:
        out["straddle_bits"] = np.packbits(resolve[row_of_texel] >= 0, bitorder="little")
    return out


@dataclass
class DenoiseGuide:
    """Which texels the indirect light's denoise may average (denoise): the texels a texel's box
    may take light from are those of its chart that it reaches through open links (TexelLinks: a
    wall standing on the chart closes them) and that are ``clean``."""

    clean: np.ndarray  # (H*W,) bool: covered, valid (not inside geometry) and not straddling a wall
    open_x: np.ndarray  # (H, W) bool
    open_y: np.ndarray  # (H, W) bool
    straddling: int = 0  # texels
    closed_links: int = 0


def denoise_guide(links: TexelLinks, g, invalid: np.ndarray, resolution: int) -> DenoiseGuide:
    """invalid (T,) bool in g.texels order: inside geometry (Gather.invalid)."""
    clean = np.zeros(int(resolution) ** 2, dtype=bool)
    clean[g.texels] = ~links.straddle & ~invalid
    return DenoiseGuide(clean=clean, open_x=links.open_x, open_y=links.open_y, straddling=int(links.straddle.sum()),
                        closed_links=links.closed_links)


def _reach(open_x: np.ndarray, open_y: np.ndarray, r: int) -> dict:
    """{(dy, dx): (H, W) bool} for |dx|, |dy| <= r: texel (y, x) reaches (y + dy, x + dx) by a
    staircase path (steps toward the target only) of open links."""
    h, w = open_x.shape
    p = r + 1
    ox = np.zeros((h + 2 * p, w + 2 * p), dtype=bool)
    oy = np.zeros_like(ox)
    ox[p:p + h, p:p + w] = open_x
    oy[p:p + h, p:p + w] = open_y

    def at(image, dy, dx):  # image at (y + dy, x + dx) for every (y, x)
        return image[p + dy:p + dy + h, p + dx:p + dx + w]

    reach = {(0, 0): np.ones((h, w), dtype=bool)}
    for dist in range(1, 2 * r + 1):
        for dy in range(-r, r + 1):
            dx_abs = dist - abs(dy)
            if dx_abs < 0 or dx_abs > r:
                continue
            for dx in sorted({dx_abs, -dx_abs}):
                v = np.zeros((h, w), dtype=bool)
                if dx:
                    sx = 1 if dx > 0 else -1
                    # the link from (dy, dx - sx) to (dy, dx): open_x at the left one of the two
                    v |= reach[(dy, dx - sx)] & at(ox, dy, min(dx, dx - sx))
                if dy:
                    sy = 1 if dy > 0 else -1
                    v |= reach[(dy - sy, dx)] & at(oy, min(dy, dy - sy), dx)
                reach[(dy, dx)] = v
    return reach


def _chart_taps(chart: np.ndarray, size: int, guide: DenoiseGuide | None = None):
    """The taps of a size x size box that a texel does not average: those in another chart than its
    own (or outside the image), and with a ``guide``, for covered texels also those it does not
    reach through open links or that are not clean (the texel itself always counts). Found once
    for every layer and pass: (count (H, W) float32 taps averaged, [(flat offset, texels (n,)
    whose tap at that offset is left out), ...])."""
    h, w = chart.shape
    r = size // 2
    yy, xx = np.mgrid[0:h, 0:w]
    count = np.full((h, w), float(size * size), dtype=np.float32)
    flat_chart = chart.reshape(-1)
    reach = None
    if guide is not None:
        reach = _reach(guide.open_x, guide.open_y, r)
        covered = flat_chart >= 0
    taps = []
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            inside = (yy + dy >= 0) & (yy + dy < h) & (xx + dx >= 0) & (xx + dx < w)
            count -= ~inside  # taps outside the image: zeros in the sum already
            t = np.flatnonzero(inside.reshape(-1))
            skip = flat_chart[t + dy * w + dx] != flat_chart[t]
            if guide is not None and (dy, dx) != (0, 0):
                skip |= covered[t] & (~guide.clean[t + dy * w + dx] | ~reach[(dy, dx)].reshape(-1)[t])
            t = t[skip]
            if len(t):
                count.reshape(-1)[t] -= 1
                taps.append((dy * w + dx, t))
    return np.maximum(count, 1.0), taps


def _chart_box(layers: np.ndarray, count: np.ndarray, taps, size: int) -> np.ndarray:
    """viewer.codec.prefilter.chart_box_blur with the taps of _chart_taps: (k, H, W, C) float32."""
    from scipy import ndimage

    k, h, w, c = layers.shape
    total = ndimage.uniform_filter(layers, size=(1, size, size, 1), mode="constant", cval=0.0)
    total *= np.float32(size * size)
    flat, out = layers.reshape(k, h * w, c), total.reshape(k, h * w, c)
    for offset, t in taps:
        out[:, t] -= flat[:, t + offset]
    total /= count[None, :, :, None]
    return total


def denoise(indirect: np.ndarray, texels: np.ndarray, chart_image: np.ndarray, size: int,
            guide: DenoiseGuide | None = None) -> np.ndarray:
    """Chart-aware size x size box (BOUNCE_BLUR_PASSES times: a tent) of the indirect coefficient
    layers (T, 3, K); texels (T,) the flat atlas index of each row. ``chart_image`` (H, W) int32
    chart of each covered texel, -1 elsewhere (never averaged in). Without a guide each pass is
    viewer.codec.prefilter.chart_box_blur (tested equal), its taps found once; with one, a texel
    averages only the clean texels it reaches through open links (DenoiseGuide)."""
    if size <= 1 or constants.BOUNCE_BLUR_PASSES <= 0:
        return indirect
    t, c, k = indirect.shape
    h, w = chart_image.shape
    out = np.empty_like(indirect)
    count, taps = _chart_taps(chart_image, size, guide)
    step = 8
    for k0 in range(0, k, step):
        kk = min(step, k - k0)
        layers = np.zeros((kk, h * w, c), dtype=np.float32)
        layers[:, texels] = indirect[:, :, k0:k0 + kk].transpose(2, 0, 1)
        blurred = layers.reshape(kk, h, w, c)
        for _ in range(constants.BOUNCE_BLUR_PASSES):
            blurred = _chart_box(blurred, count, taps, size)
        out[:, :, k0:k0 + kk] = blurred.reshape(kk, h * w, c)[:, texels].transpose(1, 2, 0)
    return out


def direct_coefficients(direct: np.ndarray, sky: np.ndarray, emission: np.ndarray, phases: np.ndarray,
                        light, keep: int) -> np.ndarray:
    """C0 (T, 3, K): the first ``keep`` DCT coefficients along time of E0 = sun_rgb d + S sky_rgb
    V_sky sky_scale(p) + G_emit, with ``light`` a viewer.light.SunLight (S its sky strength).
    direct (N, T) the sun scalar; sky (T,); emission (T, 3)."""
    from viewer.signal import dct

    n = direct.shape[0]
    basis = dct.weights(np.arange(n), n, keep).astype(np.float32)  # (N, K)
    c_sun = (basis.T @ direct).T  # (T, K)
    c_sky = basis.T @ light.sky_scale(phases).astype(np.float32)  # (K,)
    sun = light.sun_rgb_f32
    skyc = np.float32(light.sky_strength) * light.sky_rgb_f32
    c0 = sun[None, :, None] * c_sun[:, None, :] + (skyc[None, :, None] * sky[:, None, None]) * c_sky[None, None, :]
    c0[:, :, 0] += emission * np.float32(np.sqrt(n))
    return c0.astype(np.float32)
