"""One lightmap atlas for the whole scene, from xatlas.

The atlas is ``resolution x resolution`` texels. xatlas is asked for charts with
``ATLAS_PADDING`` texels between them and its ``bilinear`` option (one more texel of room
around each chart), and the texel density (texels per metre) is searched so that the packed
charts fill the requested resolution as far as they can without exceeding it.

UV convention: ``uv`` in [0, 1]; texel (row y, column x) of an (H, W) lightmap covers
u in [x/W, (x+1)/W], v in [y/H, (y+1)/H], its centre at ((x + 0.5)/W, (y + 0.5)/H). Row 0 is
v = 0, which is also the first row OpenGL uploads, so the viewer samples with these UVs as is.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from viewer import constants
from viewer.errors import UserError
from viewer.scene import Scene

_DENSITY_SEARCH_STEPS = 6  # xatlas packs; each refines texels-per-metre toward a snug fit


@dataclass
class Atlas:
    resolution: int  # texels along each side
    uv: np.ndarray  # (F, 3, 2) float32 in [0, 1], lightmap UV of each triangle corner
    chart: np.ndarray  # (F,) int32 chart index of each triangle
    texels_per_unit: float  # texels per metre
    chart_count: int


def _pack(scene: Scene, texels_per_unit: float, padding: int):
    import xatlas

    atlas = xatlas.Atlas()
    atlas.add_mesh(scene.positions.astype(np.float32), scene.faces.astype(np.uint32),
                   scene.normals.astype(np.float32))
    pack = xatlas.PackOptions()
    pack.padding = padding
    pack.bilinear = True
    pack.resolution = 0  # never split into several atlases; the density controls the size
    pack.texels_per_unit = float(texels_per_unit)
    atlas.generate(xatlas.ChartOptions(), pack)
    return atlas


def build_atlas(scene: Scene, resolution: int, padding: int = constants.ATLAS_PADDING) -> Atlas:
    if resolution < 8:
        raise UserError(f"resolution must be at least 8 texels, got {resolution}")
    # First guess: the density at which the scene's area would fill the atlas half full.
    tri = scene.triangles
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    if area <= 0:
        raise UserError(f"scene {scene.name!r} has no surface area")
    density = resolution * np.sqrt(0.5 / area)
    best = None
    lo, hi = 0.0, None  # densities known to fit / not to fit
    for _ in range(_DENSITY_SEARCH_STEPS):
        atlas = _pack(scene, density, padding)
        side = max(atlas.width, atlas.height)
        if side <= resolution:
            lo = density
            best = (density, atlas)
            if side >= resolution - max(2, resolution // 100):
                break
        else:
            hi = density
        # the packed side grows about linearly with the density
        if hi is None:
            density = density * resolution / side * 0.995
        else:
            density = 0.5 * (lo + hi) if lo > 0 else density * resolution / side * 0.97
    while best is None:  # small atlases: shrink until it fits
        density *= 0.9
        atlas = _pack(scene, density, padding)
        if max(atlas.width, atlas.height) <= resolution:
            best = (density, atlas)
    density, atlas = best
    vmapping, indices, uvs = atlas[0]
    if len(indices) != len(scene.faces):
        raise RuntimeError("xatlas changed the number of triangles")
    # xatlas keeps the face order; its UVs are normalised by its own width and height.
    uv_texels = uvs * np.array([atlas.width, atlas.height], dtype=np.float64)
    uv = (uv_texels[indices] / resolution).astype(np.float32)
    chart = np.full(len(scene.faces), -1, dtype=np.int32)
    for c in range(atlas.get_mesh_chart_count(0)):
        chart[np.asarray(atlas.get_mesh_chart(0, c).faces, dtype=np.int64)] = c
    return Atlas(resolution=resolution, uv=uv, chart=chart, texels_per_unit=float(density),
                 chart_count=int(atlas.chart_count))
