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
do). Emission (Material.emissive, an exitance in display units) is gathered on the same rays as
G_emit(x) = (1/M) sum_j M_e(y_j): a constant part of the direct term that bounces with the rest.

The gather rays are the sky rays (SKY_RAYS per texel, a Halton set mapped to the cosine-weighted
hemisphere, turned per texel by sky_frames, leaving from the texel's jittered, offset points),
traced as closest-hit rays where bounce light or emission is wanted: a miss is sky (V_sky, the
same as the occlusion rays would give), a hit is a row of T; the tracing processes turn each hit
into its texel (raytrace.gather_free_count). One set of rays instead of two: measured on
thesis-room at 1024^2, a separate in-process gather from the texel centres took 22.7 s, the
merged one 4.8 s (the sky term alone, occlusion rays: 2.5 s).

E = E0 + sum_{b=1..B} T^b (rho E0). T is linear in space and the DCT along time is linear, so
the bounces run on the first K_B coefficient layers of E0 (viewer/codec/dct.py basis) instead of
the N samples; the indirect light is then blurred within charts (it is smooth in space) and
added back to each sample.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse

from viewer import constants


@dataclass
class Gather:
    """The traced gather: the operator and what came with it, in the tracer's row order."""

    operator: scipy.sparse.csr_matrix  # (T, T) float32, T[x, y] = hits of x's rays in y / M
    emission: np.ndarray  # (T, 3) float32 G_emit (zeros when the scene has no emission)
    backface: np.ndarray  # (T,) float32 share of each texel's rays that hit a back face
    invalid: np.ndarray  # (T,) bool: inside geometry
    fill: np.ndarray  # (T,) int64: the texel whose bounce light each texel uses (itself if valid)
    rays: int = 0
    embree_s: float = 0.0
    seconds: float = 0.0
    notes: list = field(default_factory=list)


def emissive_faces(scene) -> np.ndarray:
    """(F, 3) float32 exitance of each face (its material's emissive; the texture is not sampled)."""
    e = np.asarray([m.emissive for m in scene.materials], dtype=np.float64).reshape(-1, 3)
    if e.size == 0:
        return np.zeros((len(scene.faces), 3), dtype=np.float32)
    return e[scene.face_material].astype(np.float32)


def fill_from_chart(valid: np.ndarray, xy: np.ndarray, chart: np.ndarray) -> np.ndarray:
    """(T,) index of the nearest valid texel of the same chart for every texel (itself where valid;
    itself too where its chart has no valid texel)."""
    from scipy.spatial import cKDTree

    t = len(valid)
    fill = np.arange(t, dtype=np.int64)
    bad = np.flatnonzero(~valid)
    good = np.flatnonzero(valid)
    if not len(bad) or not len(good):
        return fill
    # charts far apart along a third axis: the nearest valid point is in the texel's own chart
    # whenever that chart has one
    big = 4.0 * (xy.max() + 1.0)
    pts = np.column_stack([xy.astype(np.float64), chart.astype(np.float64) * big])
    _, nearest = cKDTree(pts[good]).query(pts[bad])
    src = good[nearest]
    same = chart[src] == chart[bad]
    fill[bad[same]] = src[same]
    return fill


def gather_tables(scene, atlas_uv: np.ndarray, resolution: int, row_of_texel: np.ndarray, rays: int) -> dict:
    """What the tracing processes need to turn a hit into a texel row (raytrace.gather_free_count):
    per face the affine map barycentrics (u, v) -> atlas texel coordinates, the row of every atlas
    texel's nearest covered texel, and per face its emission (None where nothing emits)."""
    uvt = atlas_uv.astype(np.float64) * float(resolution)  # (F, 3, 2)
    e1, e2 = uvt[:, 1] - uvt[:, 0], uvt[:, 2] - uvt[:, 0]
    face_uv = np.stack([uvt[:, 0, 0], e1[:, 0], e2[:, 0], uvt[:, 0, 1], e1[:, 1], e2[:, 1]], axis=1)
    emit = emissive_faces(scene)
    return {"face_uv": face_uv.astype(np.float32), "row_of_texel": row_of_texel.astype(np.int32),
            "face_emit": emit if np.any(emit > 0) else None, "face_twin": face_twins(scene), "rays": int(rays)}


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


def build_operator(result: dict, rays: int, texels: np.ndarray, chart: np.ndarray, resolution: int) -> Gather:
    """The gather's operator from the traced hits (TracePool.gather_result), in the tracer's row
    order. texels (T,) flat atlas index of each row; chart (T,) its chart."""
    t0 = time.perf_counter()
    hits, back = result["hits"], result["back"]
    t = hits.shape[1]
    backface = back.astype(np.float32) / np.float32(rays)
    invalid = backface > constants.BACKFACE_INVALID
    res = int(resolution)
    xy = np.column_stack([texels % res, texels // res])
    fill = fill_from_chart(~invalid, xy, chart)
    hits = hits.T  # (T, M), rows in order
    keep = hits >= 0
    keep[invalid] = False  # rows of texels inside geometry are dropped (their light comes from `fill`)
    cols = hits[keep]
    indptr = np.zeros(t + 1, dtype=np.int64)
    np.cumsum(keep.sum(axis=1), out=indptr[1:])
    if indptr[-1] < np.iinfo(np.int32).max:
        indptr = indptr.astype(np.int32)
    data = np.full(len(cols), 1.0 / rays, dtype=np.float32)
    op = scipy.sparse.csr_matrix((data, cols, indptr), shape=(t, t))
    if "emit" in result:
        emission = (result["emit"] / np.float32(rays)).astype(np.float32)[fill]
    else:
        emission = np.zeros((t, 3), dtype=np.float32)
    return Gather(operator=op, emission=emission, backface=backface, invalid=invalid, fill=fill,
                  rays=t * rays, seconds=time.perf_counter() - t0)


def bounce_coefficients(gather: Gather, c0: np.ndarray, albedo: np.ndarray, bounces: int, progress=None):
    """X_1 = T (rho C0), X_{b+1} = T (rho X_b); returns (sum_b X_b, [X_b DC energy per bounce]).

    c0 (T, 3, K) float32 coefficient layers of E0; albedo (T, 3)."""
    from concurrent.futures import ThreadPoolExecutor

    from viewer.bake.parallel import cores

    t, c, k = c0.shape
    rho = albedo.astype(np.float32)[:, :, None]
    x = c0
    total = np.zeros_like(c0)
    energy = []
    # scipy's sparse product releases the GIL: row blocks of T on threads (measured 1.65x on 2 cores)
    parts = max(1, min(cores(), t // 4096))
    bounds = np.linspace(0, t, parts + 1).astype(int)
    blocks = [gather.operator[a:b] for a, b in zip(bounds[:-1], bounds[1:])] if parts > 1 else [gather.operator]
    pool = ThreadPoolExecutor(parts) if parts > 1 else None

    def apply(source):
        if pool is None:
            return gather.operator @ source
        out = np.empty((t, source.shape[1]), dtype=np.float32)

        def one(i):
            out[bounds[i]:bounds[i + 1]] = blocks[i] @ source

        list(pool.map(one, range(parts)))
        return out

    try:
        for _ in range(bounces):
            x = apply((rho * x).reshape(t, c * k)).reshape(t, c, k).astype(np.float32, copy=False)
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
    return total, energy


def _chart_taps(chart: np.ndarray, size: int):
    """The taps of a size x size box that fall in another chart than their texel's (or outside the
    image), found once for every layer and pass: (count (H, W) float32 taps in the texel's own chart,
    [(flat offset, texels (n,) whose tap at that offset is in another chart), ...])."""
    h, w = chart.shape
    r = size // 2
    yy, xx = np.mgrid[0:h, 0:w]
    count = np.full((h, w), float(size * size), dtype=np.float32)
    flat_chart = chart.reshape(-1)
    taps = []
    for dy in range(-r, r + 1):
        for dx in range(-r, r + 1):
            inside = (yy + dy >= 0) & (yy + dy < h) & (xx + dx >= 0) & (xx + dx < w)
            count -= ~inside  # taps outside the image: zeros in the sum already
            t = np.flatnonzero(inside.reshape(-1))
            t = t[flat_chart[t + dy * w + dx] != flat_chart[t]]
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


def denoise(indirect: np.ndarray, texels: np.ndarray, chart_image: np.ndarray, size: int) -> np.ndarray:
    """Chart-aware size x size box (BOUNCE_BLUR_PASSES times: a tent) of the indirect coefficient
    layers (T, 3, K); texels (T,) the flat atlas index of each row. ``chart_image`` (H, W) int32
    chart of each covered texel, -1 elsewhere (never averaged in). Each pass is
    viewer.codec.prefilter.chart_box_blur (tested equal), its taps found once."""
    if size <= 1 or constants.BOUNCE_BLUR_PASSES <= 0:
        return indirect
    t, c, k = indirect.shape
    h, w = chart_image.shape
    out = np.empty_like(indirect)
    count, taps = _chart_taps(chart_image, size)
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
                        sky_strength: float, keep: int) -> np.ndarray:
    """C0 (T, 3, K): the first ``keep`` DCT coefficients along time of E0 = SUN_RGB d + S SKY_RGB
    V_sky sky_scale(p) + G_emit. direct (N, T) the sun scalar; sky (T,); emission (T, 3)."""
    from viewer.codec import dct
    from viewer.sun import sky_scale

    n = direct.shape[0]
    basis = dct.weights(np.arange(n), n, keep).astype(np.float32)  # (N, K)
    c_sun = (basis.T @ direct).T  # (T, K)
    c_sky = basis.T @ sky_scale(phases).astype(np.float32)  # (K,)
    sun = np.asarray(constants.SUN_RGB, dtype=np.float32)
    skyc = np.float32(sky_strength) * np.asarray(constants.SKY_RGB, dtype=np.float32)
    c0 = sun[None, :, None] * c_sun[:, None, :] + (skyc[None, :, None] * sky[:, None, None]) * c_sky[None, None, :]
    c0[:, :, 0] += emission * np.float32(np.sqrt(n))
    return c0.astype(np.float32)
