"""An independent reference renderer for the bake's lighting: Monte Carlo path tracing.

Shares nothing with ``viewer/bake`` beyond the scene's triangles, the per-face albedo and emission
of its materials, and the sun and sky of ``viewer/light.py``. It estimates
the irradiance E(x, p) at given surface points x with normals n (before the receiver's albedo):

    E(x, p) = sun_strength * SUN_RGB * max(n.s(p), 0) * V_sun(x)                         (direct sun)
            + S * SKY_RGB * sky_scale(p) * P[a cosine-weighted ray from x escapes]   (sky)
            + E[M_e(y)] over the first hit y of a cosine-weighted ray               (emission seen)
            + bounces: E[rho(y) * E(y, p)] over the same first hits, up to B of them.

A path leaves x along a cosine-weighted direction (pdf cos/pi, so the irradiance estimator of
a radiance L_o(y) = rho E(y) / pi + M_e / pi is rho E(y) + M_e, no other weight). At each vertex
y_k (y_0 = x) the path adds its throughput beta_k (the product of the albedos of y_1..y_k) times
the sun at y_k (next-event estimation: one occlusion ray, a point has no soft shadow), then
continues: a ray that escapes adds beta_k * sky, a front-face hit y_{k+1} adds beta_k * M_e(y_{k+1})
and, if k < B, multiplies beta by rho(y_{k+1}). A back-face hit absorbs the path (single-sided
surfaces; the back twins of double-sided materials are recognised and hit from their front).
Every term of index k has had exactly k reflections: the sum of the terms k <= B is the answer
with B bounces, the terms k >= 1 are the bounce light.

The paths do not depend on the sun: they are traced once (:meth:`Reference.trace`) and then lit
for any number of phases (:meth:`Paths.irradiance`), one occlusion ray per vertex and phase.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from viewer import constants
from viewer.light import sky_scale, toward_sun


def _frame(n: np.ndarray):
    """Two unit tangents orthogonal to unit normals n (k, 3), from a helper axis (not the bake's)."""
    helper = np.where(np.abs(n[:, :1]) < 0.6, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    t = np.cross(helper, n)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    b = np.cross(n, t)
    return t, b


def cosine_directions(n: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """One cosine-weighted direction about each unit normal (k, 3), independent uniform numbers."""
    u1, u2 = rng.random(len(n)), rng.random(len(n))
    r, phi = np.sqrt(u1), 2.0 * np.pi * u2
    t, b = _frame(n)
    d = (r * np.cos(phi))[:, None] * t + (r * np.sin(phi))[:, None] * b + np.sqrt(np.maximum(0.0, 1.0 - u1))[:, None] * n
    return d / np.linalg.norm(d, axis=1, keepdims=True)


class Reference:
    """Triangles (F, 3, 3) with a per-face albedo (F, 3) and exitance (F, 3), in one Embree scene."""

    def __init__(self, triangles, albedo, emission=None, offset: float | None = None):
        from embreex.mesh_construction import TriangleMesh
        from embreex.rtcore_scene import EmbreeScene

        self.tri = np.asarray(triangles, dtype=np.float64)
        f = len(self.tri)
        self.albedo = np.broadcast_to(np.asarray(albedo, dtype=np.float64), (f, 3)).copy()
        self.emission = (np.zeros((f, 3)) if emission is None else
                         np.broadcast_to(np.asarray(emission, dtype=np.float64), (f, 3)).copy())
        n = np.cross(self.tri[:, 1] - self.tri[:, 0], self.tri[:, 2] - self.tri[:, 0])
        self.face_normal = n / np.linalg.norm(n, axis=1, keepdims=True)
        lo, hi = self.tri.reshape(-1, 3).min(axis=0), self.tri.reshape(-1, 3).max(axis=0)
        # origins leave the surface by this much along its normal (float32 safe at the scene's size)
        self.offset = float(offset if offset is not None else 2e-5 * np.linalg.norm(hi - lo))
        self.twin = self._twins()
        self._scene = EmbreeScene()
        self._mesh = TriangleMesh(self._scene, np.ascontiguousarray(self.tri, dtype=np.float32))

    @classmethod
    def from_scene(cls, scene, **kw) -> "Reference":
        """A viewer Scene: albedo = the face's material baseColorFactor x the mean COLOR_0 of its corners
        (textures ignored), exitance = its material's emissive (x strength)."""
        mat = np.asarray([m.base_color[:3] for m in scene.materials], dtype=np.float64)
        em = np.asarray([m.emissive for m in scene.materials], dtype=np.float64)
        colour = scene.colour[scene.faces][:, :, :3].astype(np.float64).mean(axis=1)
        return cls(scene.triangles, mat[scene.face_material] * colour, em[scene.face_material], **kw)

    def _twins(self) -> np.ndarray:
        """Per face, the index of a coincident face of opposite orientation (double-sided copies), or -1."""
        key = {}
        twin = np.full(len(self.tri), -1, dtype=np.int64)
        for i, t in enumerate(np.round(self.tri, 6)):
            k = tuple(sorted(map(tuple, t)))
            if k in key:
                j = key[k]
                if np.dot(self.face_normal[i], self.face_normal[j]) < -0.99:
                    twin[i], twin[j] = j, i
            else:
                key[k] = i
        return twin

    # --- rays ---------------------------------------------------------------------------------
    def closest(self, origins, dirs):
        """-> (face (k,) int, -1 miss; points (k, 3); front (k,) bool)."""
        r = self._scene.run(np.ascontiguousarray(origins, dtype=np.float32),
                            np.ascontiguousarray(dirs, dtype=np.float32), output=1)
        face = r["primID"].astype(np.int64)
        hit = face >= 0
        u, v = r["u"].astype(np.float64), r["v"].astype(np.float64)
        t = self.tri[np.maximum(face, 0)]
        points = (1 - u - v)[:, None] * t[:, 0] + u[:, None] * t[:, 1] + v[:, None] * t[:, 2]
        front = hit & (np.einsum("ij,ij->i", dirs, self.face_normal[np.maximum(face, 0)]) < 0)
        # a back-face hit on a double-sided copy is a front-face hit on its twin
        flip = hit & ~front & (self.twin[np.maximum(face, 0)] >= 0)
        face = np.where(flip, self.twin[np.maximum(face, 0)], face)
        return face, points, front | flip

    def occluded(self, origins, dirs) -> np.ndarray:
        r = self._scene.run(np.ascontiguousarray(origins, dtype=np.float32),
                            np.ascontiguousarray(dirs, dtype=np.float32), query="OCCLUDED")
        return r == 0

    # --- paths --------------------------------------------------------------------------------
    def trace(self, points, normals, paths: int, bounces: int, seed: int = 1) -> "Paths":
        """``paths`` cosine-weighted paths of up to ``bounces`` reflections from each point (P, 3)
        with unit normal (P, 3)."""
        rng = np.random.default_rng(seed)
        pts = np.asarray(points, dtype=np.float64)
        nrm = np.asarray(normals, dtype=np.float64)
        nrm = nrm / np.linalg.norm(nrm, axis=1, keepdims=True)
        p = len(pts)
        pos = np.repeat(pts, paths, axis=0)
        nor = np.repeat(nrm, paths, axis=0)
        beta = np.ones((p * paths, 3))
        alive = np.ones(p * paths, dtype=bool)
        vertices, escape, emitted = [], [], []
        backface = None
        for k in range(bounces + 1):
            vertices.append((pos.copy(), nor.copy(), beta * alive[:, None]))
            d = cosine_directions(nor, rng)
            face, hit, front = self.closest(pos + self.offset * nor, d)
            miss = alive & (face < 0)
            escape.append(beta * miss[:, None])
            good = alive & (face >= 0) & front
            if k == 0:  # share of each point's first rays that hit a back face: inside geometry
                backface = (~front & (face >= 0)).reshape(p, paths).mean(axis=1)
            fc = np.maximum(face, 0)
            emitted.append(beta * (good[:, None] * self.emission[fc]))
            alive = good
            if k < bounces:
                beta = beta * self.albedo[fc]
                pos = np.where(alive[:, None], hit, pos)
                nor = np.where(alive[:, None], self.face_normal[fc], nor)
        return Paths(self, p, paths, bounces, vertices, escape, emitted, backface)

    def sun_visible(self, points, normals, phase: float, yaw_deg: float = constants.SUN_YAW_DEG) -> np.ndarray:
        """(P,) bool: the sun is above the point's horizon and nothing is in the way."""
        s = toward_sun(phase, yaw_deg)
        nrm = np.asarray(normals, dtype=np.float64)
        o = np.asarray(points, dtype=np.float64) + self.offset * nrm
        return (nrm @ s > 0) & ~self.occluded(o, np.broadcast_to(s, o.shape))


@dataclass
class Paths:
    ref: Reference
    points: int
    paths: int
    bounces: int
    vertices: list  # per depth k: (positions, normals, throughput beta_k (0 where the path ended))
    escape: list  # per depth k: beta_k where the ray from vertex k escaped
    emitted: list  # per depth k: beta_k * M_e of the face the ray from vertex k hit (front)
    backface: np.ndarray  # (P,) share of each point's first rays that hit a back face

    def irradiance(self, phase: float, yaw_deg: float = constants.SUN_YAW_DEG, sky_strength: float = 1.0,
                   sun_strength: float = 1.0):
        """-> (mean (P, B+1, 3), standard error (P, B+1, 3)): the term of each reflection count k."""
        s = toward_sun(phase, yaw_deg)
        sun = sun_strength * np.asarray(constants.SUN_RGB, dtype=np.float64)
        sky = sky_strength * float(sky_scale(phase)) * np.asarray(constants.SKY_RGB, dtype=np.float64)
        per_path = np.zeros((self.points * self.paths, self.bounces + 1, 3))
        for k, (pos, nor, beta) in enumerate(self.vertices):
            cos = nor @ s
            lit = (cos > 0) & (beta.max(axis=1) > 0)
            if sun_strength and lit.any():
                o = pos[lit] + self.ref.offset * nor[lit]
                free = ~self.ref.occluded(o, np.broadcast_to(s, o.shape))
                idx = np.flatnonzero(lit)[free]
                per_path[idx, k] += beta[idx] * (cos[idx, None] * sun)
            per_path[:, k] += self.escape[k] * sky + self.emitted[k]
        per_path = per_path.reshape(self.points, self.paths, self.bounces + 1, 3)
        mean = per_path.mean(axis=1)
        err = per_path.std(axis=1) / np.sqrt(self.paths)
        return mean, err


# --- closed forms -------------------------------------------------------------------------------

def corner_form_factor(a: float, b: float, h: float) -> float:
    """Form factor from a differential area to a parallel a x b rectangle at distance h, the area's
    normal through one corner of the rectangle (e.g. Howell's catalogue, configuration B-3)."""
    x, y = a / h, b / h
    sx, sy = np.sqrt(1 + x * x), np.sqrt(1 + y * y)
    return float((x / sx * np.arctan(y / sx) + y / sy * np.arctan(x / sy)) / (2 * np.pi))


def rectangle_form_factor(x0: float, x1: float, y0: float, y1: float, h: float) -> float:
    """Differential area at the origin (normal +z) to the rectangle [x0, x1] x [y0, y1] at height h,
    by superposition of corner rectangles (signed)."""
    def signed(x, y):
        return np.sign(x) * np.sign(y) * corner_form_factor(abs(x), abs(y), h) if x and y else 0.0
    return float(signed(x1, y1) - signed(x0, y1) - signed(x1, y0) + signed(x0, y0))


def quad_triangles(corners) -> np.ndarray:
    """Four corners counter-clockwise seen from the front -> (2, 3, 3) triangles."""
    c = np.asarray(corners, dtype=np.float64)
    return np.stack([c[[0, 1, 2]], c[[0, 2, 3]]])


def box_inward(lo, hi) -> np.ndarray:
    """The six faces of the box [lo, hi], facing inward: (12, 3, 3)."""
    lo, hi = np.asarray(lo, dtype=np.float64), np.asarray(hi, dtype=np.float64)
    centre = 0.5 * (lo + hi)
    out = []
    for axis in range(3):
        u, v = (axis + 1) % 3, (axis + 2) % 3
        for side in (lo, hi):
            c = np.zeros((4, 3))
            c[:, axis] = side[axis]
            c[:, u] = [lo[u], hi[u], hi[u], lo[u]]
            c[:, v] = [lo[v], lo[v], hi[v], hi[v]]
            t = quad_triangles(c)
            n = np.cross(t[0, 1] - t[0, 0], t[0, 2] - t[0, 0])
            if np.dot(n, centre - c[0]) < 0:
                t = t[:, [0, 2, 1]]
            out.append(t)
    return np.concatenate(out)
