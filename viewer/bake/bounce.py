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
from viewer.bake.gbuffer import halton
from viewer.bake.raytrace import _orthonormal_basis


@dataclass
class Gather:
    """The traced gather: the operator and what came with it, in g.texels order."""

    operator: scipy.sparse.csr_matrix  # (T, T) float32, T[x, y] = hits of x's rays in y / M
    emission: np.ndarray  # (T, 3) float32 G_emit (zeros when the scene has no emission)
    backface: np.ndarray  # (T,) float32 share of each texel's rays that hit a back face
    invalid: np.ndarray  # (T,) bool: inside geometry
    fill: np.ndarray  # (T,) int64: the texel whose bounce light each texel uses (itself if valid)
    rays: int = 0
    embree_s: float = 0.0
    seconds: float = 0.0
    notes: list = field(default_factory=list)


def gather_directions(rays: int) -> np.ndarray:
    """(rays, 2) the low-discrepancy set in the unit square (Halton 2, 3) the directions come from."""
    return halton(rays)


def _malley(u: np.ndarray) -> np.ndarray:
    """(..., 2) in [0, 1)^2 -> (..., 3) cosine-weighted unit directions about +z (Malley's method)."""
    r = np.sqrt(u[..., 0])
    phi = 2.0 * np.pi * u[..., 1]
    return np.stack([r * np.cos(phi), r * np.sin(phi), np.sqrt(np.maximum(0.0, 1.0 - u[..., 0]))], axis=-1)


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


def trace_gather(scene, triangles, atlas_uv, g, chart, resolution: int, rays: int, seed: int,
                 offset: float, progress=None) -> Gather:
    """Trace ``rays`` cosine-weighted closest-hit rays from every covered texel's centre point and
    build the operator. ``chart`` (T,) the chart of each texel (g.texels order)."""
    from embreex.mesh_construction import TriangleMesh
    from embreex.rtcore_scene import EmbreeScene

    t0 = time.perf_counter()
    res = int(resolution)
    t = len(g.texels)
    flat_face = g.face.reshape(-1)[g.texels]
    face_n = scene.face_normals.astype(np.float32)
    geo_n = face_n[flat_face]
    normal = g.normal.reshape(-1, 3)[g.texels].astype(np.float64)
    origins = (g.position.reshape(-1, 3)[g.texels] + geo_n * np.float32(offset)).astype(np.float32)
    tx, ty = _orthonormal_basis(normal)
    rng = np.random.default_rng(seed)
    shift = rng.random((t, 2))  # Cranley-Patterson rotation per texel
    base = gather_directions(rays)
    emit_face = emissive_faces(scene)
    emits = bool(np.any(emit_face > 0))
    # lightmap texel of each hit: barycentrics -> atlas uv -> texel -> nearest covered texel
    from viewer.dilate import nearest_covered

    nearest = nearest_covered(g.mask)
    to_row = np.full(res * res, -1, dtype=np.int64)
    to_row[g.texels] = np.arange(t)
    uv = atlas_uv.astype(np.float32)

    escene = EmbreeScene()
    _mesh = TriangleMesh(escene, np.ascontiguousarray(triangles, dtype=np.float32))  # noqa: F841
    hits = np.empty((t, rays), dtype=np.int32)
    back = np.zeros(t, dtype=np.int32)
    emission = np.zeros((t, 3), dtype=np.float64)
    embree_s = 0.0
    for k in range(rays):
        local = _malley(np.mod(base[k][None, :] + shift, 1.0))  # (T, 3) in each texel's frame
        d = (tx * local[:, :1] + ty * local[:, 1:2] + normal * local[:, 2:3]).astype(np.float32)
        s = time.perf_counter()
        out = escene.run(origins, d, output=1)
        embree_s += time.perf_counter() - s
        prim = out["primID"]
        hit = prim >= 0
        p = np.where(hit, prim, 0)
        facing_away = np.einsum("ij,ij->i", d, face_n[p]) > 0.0
        is_back = hit & facing_away
        front = hit & ~facing_away
        back += is_back
        u, v = out["u"], out["v"]
        corner = uv[p]  # (T, 3, 2)
        huv = corner[:, 0] * (1.0 - u - v)[:, None] + corner[:, 1] * u[:, None] + corner[:, 2] * v[:, None]
        x = np.clip((huv[:, 0] * res).astype(np.int64), 0, res - 1)
        y = np.clip((huv[:, 1] * res).astype(np.int64), 0, res - 1)
        row = to_row[nearest[y * res + x]]
        hits[:, k] = np.where(front, row, -1)
        if emits:
            emission += np.where(front[:, None], emit_face[p], 0.0)
        if progress is not None:
            progress(1)
    backface = back.astype(np.float32) / np.float32(rays)
    invalid = backface > constants.BACKFACE_INVALID
    xy = np.column_stack([g.texels % res, g.texels // res])
    fill = fill_from_chart(~invalid, xy, chart)
    keep = hits >= 0
    keep[invalid] = False  # rows of texels inside geometry are dropped (their light comes from `fill`)
    cols = hits[keep]
    indptr = np.zeros(t + 1, dtype=np.int64)
    np.cumsum(keep.sum(axis=1), out=indptr[1:])
    if indptr[-1] < np.iinfo(np.int32).max:
        indptr = indptr.astype(np.int32)
    data = np.full(len(cols), 1.0 / rays, dtype=np.float32)
    op = scipy.sparse.csr_matrix((data, cols, indptr), shape=(t, t))
    emission = (emission / rays).astype(np.float32)
    emission = emission[fill]
    return Gather(operator=op, emission=emission, backface=backface, invalid=invalid, fill=fill,
                  rays=t * rays, embree_s=embree_s, seconds=time.perf_counter() - t0)


def bounce_coefficients(gather: Gather, c0: np.ndarray, albedo: np.ndarray, bounces: int, progress=None):
    """X_1 = T (rho C0), X_{b+1} = T (rho X_b); returns (sum_b X_b, [X_b DC energy per bounce]).

    c0 (T, 3, K) float32 coefficient layers of E0; albedo (T, 3)."""
    t, c, k = c0.shape
    rho = albedo.astype(np.float32)[:, :, None]
    x = c0
    total = np.zeros_like(c0)
    energy = []
    for _ in range(bounces):
        x = (gather.operator @ (rho * x).reshape(t, c * k)).reshape(t, c, k).astype(np.float32, copy=False)
        x = x[gather.fill]
        total += x
        energy.append(float(x[:, :, 0].sum(dtype=np.float64)))
        if progress is not None:
            progress(1)
    return total, energy


def denoise(indirect: np.ndarray, g, chart_image: np.ndarray, size: int) -> np.ndarray:
    """Chart-aware size x size box of the indirect coefficient layers (T, 3, K), in g.texels order.
    ``chart_image`` (H*W,) int32 chart of each covered texel, -1 elsewhere (never averaged in)."""
    from viewer.codec.prefilter import chart_box_blur

    if size <= 1:
        return indirect
    t, c, k = indirect.shape
    h, w = g.mask.shape
    out = np.empty_like(indirect)
    chart = chart_image.reshape(h, w)
    step = 8
    for k0 in range(0, k, step):
        kk = min(step, k - k0)
        layers = np.zeros((kk, h * w, c), dtype=np.float32)
        layers[:, g.texels] = indirect[:, :, k0:k0 + kk].transpose(2, 0, 1)
        blurred = chart_box_blur(layers.reshape(kk, h, w, c), chart, size).reshape(kk, h * w, c)
        out[:, :, k0:k0 + kk] = blurred[:, g.texels].transpose(1, 2, 0)
    return out


def direct_coefficients(direct: np.ndarray, sky: np.ndarray, emission: np.ndarray, phases: np.ndarray,
                        sky_strength: float, keep: int) -> np.ndarray:
    """C0 (T, 3, K): the first ``keep`` DCT coefficients along time of E0 = SUN_RGB d + S SKY_RGB
    V_sky sky_scale(p) + G_emit. direct (N, T) the sun scalar in g.texels order; sky (T,)."""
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
