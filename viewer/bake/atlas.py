"""One lightmap atlas for the whole scene: the file's own lightmap UVs where they are usable,
xatlas charts elsewhere, and a texel density (texels per metre) searched to fill the atlas.

* **Lightmap UV source** (``lightmap_uv``): ``file`` uses every object's TEXCOORD_1 as given,
  ``generate`` charts every object with xatlas, ``auto`` (the default, as Unity, Unreal and Godot
  do) uses an object's TEXCOORD_1 where it is present and valid (finite, inside [0, 1], no two
  triangles overlapping) and xatlas elsewhere. An object's file UVs keep their layout: the
  object gets a rectangular block of the atlas, sized to the scene's texel density.
* **Texel density per object**: ``scales`` multiplies an object's texels per metre (a node's
  ``extras.lightmap_scale``, or ``--lightmap-scale PATTERN=S``), so a huge ground plane can
  give its texels to the buildings on it. xatlas sees an object's positions scaled by S.
* **Charts**: xatlas gets each object with its vertices welded by position (a file's split
  vertices would otherwise cut charts at every UV or normal seam).
* **Padding**: what bilinear filtering needs and no more. xatlas keeps ``padding`` texels
  around each chart's bilinear footprint (the texels a bilinear fetch anywhere on the chart
  reads), so the footprints of two charts are 2 x padding texels apart and, after dilation from
  the nearest covered texel, a fetch never reads another chart (tests/bake/test_atlas.py).
  The 5x5 blur is applied within each chart (viewer/codec/prefilter.py) and needs no padding.
* **Bounded search**: at most ``MAX_PACKS`` packs; where even the smallest density cannot fit
  the charts, a one-line error names the smallest resolution that would. xatlas computes the
  charts once (viewer/bake/xatlas_native.py) and packs them at each trial density: a pack is the
  same as a whole ``generate`` at that density, so the search finds what it found when every try
  recomputed the charts, in a fraction of the time (the binding's ``generate`` per try remains
  where the binding does not export xatlas's API).
* **Large meshes**: xatlas grows a chart one face at a time and re-checks the whole chart at each
  step, so its time grows with the square of a chart's triangles: a finely tessellated, smoothly
  curved model of 230k triangles makes a few charts of tens of thousands of triangles and takes
  many minutes. Above ``LARGE_MESH_TRIANGLES`` generated triangles, the mesh is charted in spatial
  groups of at most ``LARGE_MESH_GROUP_FACES`` triangles (halved along their longest axis until
  small enough; no chart crosses a group's border) and a chart may not grow past the area of
  ``LARGE_MESH_CHART_FACES`` triangles of the median size (xatlas's ``maxChartArea``). Smaller
  meshes, every built-in scene and zdm2 among them, are charted as before.
* **Useful density**: an atlas that gives the typical chart (the one holding the median square
  metre) less than ``MIN_USEFUL_TEXELS`` texels is refused: every chart would shrink into its
  padding. The message names the resolution that gives one texel per metre (or more, where one
  texel per metre is still too few for the scene's charts).

UV convention: ``uv`` in [0, 1]; texel (row y, column x) of an (H, W) lightmap covers
u in [x/W, (x+1)/W], v in [y/H, (y+1)/H], its centre at ((x + 0.5)/W, (y + 0.5)/H). Row 0 is
v = 0, which is also the first row OpenGL uploads, so the viewer samples with these UVs as is.
"""

from __future__ import annotations

import fnmatch
from dataclasses import dataclass, field

import numpy as np

from viewer import constants
from viewer.errors import UserError

MIN_USEFUL_TEXELS = 1.0  # the least surface, in texels, an atlas may give its typical chart
MAX_PACKS = 10  # xatlas packs per atlas (the charts are computed once)
LARGE_MESH_TRIANGLES = 65536  # generated triangles above which xatlas's charts are bounded in size
LARGE_MESH_CHART_FACES = 1000  # a large mesh's chart: at most the area of this many median triangles
LARGE_MESH_GROUP_FACES = 16384  # a large mesh is charted in spatial groups of at most this many triangles
MIN_DENSITY_FACTOR = 1e-3  # the fallback density, relative to the first guess: every chart ~1 texel
LIGHTMAP_UV_MODES = ("auto", "file", "generate")
UV_OVERLAP_RESOLUTION = 1024  # texels per side of the grid TEXCOORD_1 overlaps are tested on


@dataclass
class Atlas:
    resolution: int  # texels along each side
    uv: np.ndarray  # (F, 3, 2) float32 in [0, 1], lightmap UV of each triangle corner
    chart: np.ndarray  # (F,) int32 chart index of each triangle
    texels_per_unit: float  # texels per metre at lightmap scale 1
    chart_count: int
    object_scale: np.ndarray = None  # (O,) float64 texel-density multiplier of each object
    uv_source: list = field(default_factory=list)  # per object: "file" or "generate"
    notes: list = field(default_factory=list)  # why an object's TEXCOORD_1 was not used, etc.

    def meta(self) -> dict:
        return {"texels_per_unit": self.texels_per_unit, "charts": self.chart_count,
                "padding": constants.ATLAS_PADDING,
                "objects_file_uv": self.uv_source.count("file"), "objects_generated": self.uv_source.count("generate"),
                "lightmap_scale_min": float(self.object_scale.min()), "lightmap_scale_max": float(self.object_scale.max())}


def parse_lightmap_scale(text: str) -> tuple[str, float]:
    """'PATTERN=S' -> (pattern, S) with S in LIGHTMAP_SCALE_RANGE (UserError otherwise)."""
    from viewer.scene import LIGHTMAP_SCALE_RANGE

    pattern, sep, value = text.rpartition("=")
    lo, hi = LIGHTMAP_SCALE_RANGE
    try:
        scale = float(value)
    except ValueError:
        scale = float("nan")
    if not sep or not pattern or not np.isfinite(scale) or not (lo <= scale <= hi):
        raise UserError(f"--lightmap-scale must be PATTERN=S with S in [{lo:g}, {hi:g}], got {text!r}")
    return pattern, scale


def object_scales(scene, patterns=()) -> tuple[np.ndarray, list[str]]:
    """Each object's texel-density multiplier: 1, or the file's extras.lightmap_scale, or the last
    ``(pattern, S)`` whose glob matches the object's node or mesh name. Returns (scales (O,),
    notes about patterns that matched nothing)."""
    scales = np.array([o.lightmap_scale if o.lightmap_scale is not None else 1.0 for o in scene.objects])
    notes = []
    for pattern, value in patterns:
        hit = np.array([fnmatch.fnmatchcase(o.name, pattern) or fnmatch.fnmatchcase(o.mesh, pattern)
                        for o in scene.objects], dtype=bool)
        if not hit.any():
            notes.append(f"--lightmap-scale {pattern}={value:g} matches no node or mesh name")
        scales[hit] = value
    return scales, notes


def _area2(t: np.ndarray) -> np.ndarray:
    """(F, 3, 2) -> (F,) twice the signed area."""
    return (t[:, 1, 0] - t[:, 0, 0]) * (t[:, 2, 1] - t[:, 0, 1]) - (t[:, 1, 1] - t[:, 0, 1]) * (t[:, 2, 0] - t[:, 0, 0])


def check_file_uv(uv: np.ndarray, resolution: int = UV_OVERLAP_RESOLUTION) -> str | None:
    """Why a set of lightmap UVs (F, 3, 2) cannot be used as given, or None if it can."""
    from viewer.bake.gbuffer import _candidates

    if not np.isfinite(uv).all():
        return "TEXCOORD_1 has non-finite values"
    eps = 1e-6
    if uv.min() < -eps or uv.max() > 1 + eps:
        return f"TEXCOORD_1 leaves [0, 1] (range {uv.min():.3g} .. {uv.max():.3g})"
    area = np.abs(_area2(uv.astype(np.float64)))
    flat = int((area <= 1e-12).sum())
    if flat > max(0, len(uv) // 100):
        return f"{flat:,} triangles have no area in TEXCOORD_1"
    texels, _, score = _candidates(uv.astype(np.float64) * resolution, resolution, resolution)
    inside = texels[score > 1e-3]  # texel centres strictly inside a triangle
    overlapping = len(inside) - len(np.unique(inside))
    if overlapping:
        return f"TEXCOORD_1 has overlapping triangles ({overlapping:,} texel centres of a {resolution}^2 grid " \
               "are inside two)"
    return None


def _weld(positions: np.ndarray, faces: np.ndarray):
    """Vertices merged where their positions are bit-identical. -> (positions, faces)."""
    unique, inverse = np.unique(positions, axis=0, return_inverse=True)
    return unique, inverse.reshape(-1)[faces]


def _uv_charts(uv: np.ndarray) -> tuple[np.ndarray, int]:
    """Charts of file UVs: triangles connected through corners with the same UV. (F, 3, 2) -> ((F,), count)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    corners = uv.reshape(-1, 2)
    _, ids = np.unique(corners, axis=0, return_inverse=True)
    ids = ids.reshape(-1)
    f = len(uv)
    graph = coo_matrix((np.ones(3 * f), (np.repeat(np.arange(f), 3), ids)), shape=(f, ids.max() + 1))
    count, labels = connected_components((graph @ graph.T).tocsr(), directed=False)
    return labels.astype(np.int32), int(count)


XATLAS_MIN_AREA = 1e-4  # smallest triangle area, in xatlas's units, _Layout scales its input to


def _adopt_uncharted(chart: np.ndarray, uv: np.ndarray, faces: np.ndarray) -> None:
    """Triangles xatlas left out of every chart (too small for it even after scaling) take a point
    of a charted neighbour (one sharing a vertex; else the first charted triangle): all three
    corners at that neighbour's UV centroid and its chart, so they read its light and take no
    texels of their own. In place: chart (F,), uv (F, 3, 2) texels, faces (F, 3) welded vertices."""
    lost = np.flatnonzero(chart < 0)
    if not len(lost) or (chart < 0).all():
        return
    charted = np.flatnonzero(chart >= 0)
    owner = np.full(faces.max() + 1, -1, dtype=np.int64)
    owner[faces[charted].reshape(-1)] = np.repeat(charted, 3)
    for f in lost:
        neighbours = owner[faces[f]]
        n = neighbours[neighbours >= 0][0] if (neighbours >= 0).any() else charted[0]
        uv[f] = uv[n].mean(axis=0)
        chart[f] = chart[n]


def _spatial_groups(centroids: np.ndarray, most: int) -> np.ndarray:
    """Triangles split in halves along the longest axis of their centroids' box until each group
    has at most ``most``. centroids (F, 3) -> (F,) uint32 group index (deterministic)."""
    groups = np.zeros(len(centroids), dtype=np.uint32)
    stack, count = [np.arange(len(centroids))], 0
    while stack:
        faces = stack.pop()
        if len(faces) <= most:
            groups[faces] = count
            count += 1
            continue
        c = centroids[faces]
        axis = int(np.argmax(c.max(axis=0) - c.min(axis=0)))
        order = faces[np.argsort(c[:, axis], kind="stable")]
        stack += [order[len(order) // 2:], order[:len(order) // 2]]
    return groups


class _Layout:
    """Everything that does not change with the density: objects, their faces, welded meshes."""

    def __init__(self, scene, scales, file_objects):
        self.scene = scene
        self.faces_of = [np.flatnonzero(scene.face_object == o) for o in range(len(scene.objects))]
        self.meshes = []  # xatlas inputs: (object, faces, welded positions * scale * unit, welded faces)
        self.blocks = []  # file-UV objects: (object, faces, uv (Fo, 3, 2), bbox, texels per uv unit at density 1,
        #                   its charts, their count)
        areas = scene.face_areas
        # xatlas ignores triangles whose area is below FLT_EPSILON in its own units (1.2e-7): a
        # 1 mm x 0.2 mm bevel in metres. Its input is scaled by a power of two (exact in float32)
        # that lifts the smallest triangle well above that, and the density divided by the same.
        generated = np.isin(scene.face_object, [o for o in range(len(scene.objects)) if o not in file_objects])
        self.unit = 1.0
        if generated.any():
            smallest = float((areas * scales[scene.face_object] ** 2)[generated].min())
            largest = float(np.abs(scene.positions).max() * scales.max()) or 1.0
            if smallest < XATLAS_MIN_AREA:
                unit = 2.0 ** np.ceil(0.5 * np.log2(XATLAS_MIN_AREA / max(smallest, 1e-300)))
                self.unit = float(min(unit, 2.0 ** np.floor(np.log2(1e6 / largest))))  # coordinates below 1e6
        for o, faces in enumerate(self.faces_of):
            if not len(faces):
                continue
            if o in file_objects:
                uv = scene.uv1[scene.faces[faces]].astype(np.float64)
                lo, hi = uv.reshape(-1, 2).min(axis=0), uv.reshape(-1, 2).max(axis=0)
                uv_area = np.abs(_area2(uv)).sum() / 2
                per_unit = scales[o] * np.sqrt(areas[faces].sum() / max(uv_area, 1e-30))
                self.blocks.append((o, faces, uv, (lo, hi), per_unit, *_uv_charts(uv)))
            else:
                p, f = _weld(scene.positions[scene.faces[faces]].reshape(-1, 3).astype(np.float32),
                             np.arange(3 * len(faces)).reshape(-1, 3))
                self.meshes.append((o, faces, (p * np.float32(scales[o] * self.unit)).astype(np.float32),
                                    f.astype(np.uint32)))
        self.max_chart_area = 0.0  # xatlas's maxChartArea, in its units (0: no limit)
        self.groups = None  # (F,) spatial group of each generated triangle (large meshes)
        self._charted = None  # the xatlas charts, computed at the first pack
        if self.meshes:  # every generated object in one mesh, vertices kept apart (pack())
            starts = np.cumsum([0] + [len(p) for _, _, p, _ in self.meshes])
            self._xatlas_input = (
                np.concatenate([faces for _, faces, _, _ in self.meshes]),
                np.concatenate([p for _, _, p, _ in self.meshes]),
                np.concatenate([f + np.uint32(a) for (_, _, _, f), a in zip(self.meshes, starts)]).astype(np.uint32))
            faces, positions, indices = self._xatlas_input
            if len(faces) > LARGE_MESH_TRIANGLES:
                t = positions[indices.reshape(-1, 3)].astype(np.float64)
                area = 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)
                self.max_chart_area = float(np.median(area) * LARGE_MESH_CHART_FACES)
                self.groups = _spatial_groups(t.mean(axis=1), LARGE_MESH_GROUP_FACES)

    def _xatlas_pack(self, texels_per_unit: float, padding: int):
        """xatlas's layout of the generated objects -> (w, h, uvs (V, 2) / (w, h), indices (F, 3), charts)."""
        from viewer.bake import xatlas_native

        faces, positions, indices = self._xatlas_input
        if xatlas_native.available():
            if self._charted is None:
                self._charted = xatlas_native.ChartedMesh(positions, indices.reshape(-1, 3),
                                                          max_chart_area=self.max_chart_area, groups=self.groups)
            return self._charted.pack(texels_per_unit, padding)
        import xatlas

        atlas = xatlas.Atlas()
        atlas.add_mesh(positions, indices)  # (the binding takes no face groups: large meshes chart slowly)
        chart_options = xatlas.ChartOptions()
        chart_options.max_chart_area = self.max_chart_area
        pack = xatlas.PackOptions()
        pack.padding = padding
        pack.bilinear = True
        pack.resolution = 0  # never split into several atlases; the density controls the size
        pack.texels_per_unit = texels_per_unit
        atlas.generate(chart_options, pack)
        _, out_indices, uvs = atlas[0]
        charts = [np.asarray(atlas.get_mesh_chart(0, k).faces) for k in range(atlas.get_mesh_chart_count(0))]
        return atlas.width, atlas.height, uvs, out_indices, charts

    def pack(self, density: float, resolution: int, padding: int):
        """Lay the atlas out at ``density`` texels per metre. Returns (side, uv_texels (F, 3, 2), chart, count)
        where side is the packed extent (fits if <= resolution)."""
        f_total = len(self.scene.faces)
        uv = np.zeros((f_total, 3, 2))
        chart = np.full(f_total, -1, dtype=np.int32)
        rects = []  # (w, h, faces, uv_local, chart_local, chart count)
        if self.meshes:
            # One xatlas mesh of every generated object: objects share no vertices, so no chart
            # spans two of them. (An Atlas of several meshes crashes now and then, measured here:
            # 2 of 2 runs of 3,000 packs of thesis-room's four objects ended in a segmentation
            # fault, none of 6,000 packs of the same objects as one mesh.)
            faces, positions, indices = self._xatlas_input
            w, h, uvs, out_indices, chart_faces = self._xatlas_pack(float(density / self.unit), padding)
            if len(out_indices) != len(faces):
                raise RuntimeError("xatlas changed the number of triangles")
            local = (uvs * (w, h))[out_indices]
            charts = np.full(len(faces), -1, dtype=np.int32)
            count = len(chart_faces)
            for k in range(count):
                charts[np.asarray(chart_faces[k], dtype=np.int64)] = k
            _adopt_uncharted(charts, local, indices)
            rects.append((w, h, faces, local, charts, count))
        margin = padding + 1  # as xatlas: the bilinear footprint plus the padding
        for _, faces, fuv, (lo, hi), per_unit, charts, count in self.blocks:
            s = density * per_unit  # texels per UV unit
            size = np.ceil((hi - lo) * s).astype(int) + 2 * margin
            local = (fuv - lo) * s + margin
            rects.append((int(size[0]), int(size[1]), faces, local, charts, count))
        if len(rects) == 1:
            w, h, faces, local, charts, count = rects[0]
            uv[faces], chart[faces] = local, charts
            return max(w, h), uv, chart, count
        # shelf packing, tallest first, into a square of the requested side
        order = sorted(range(len(rects)), key=lambda i: (-rects[i][1], -rects[i][0]))
        x = y = shelf = 0
        side = 0
        charts_so_far = 0
        for i in order:
            w, h, faces, local, charts, count = rects[i]
            if x + w > resolution and x > 0:
                x, y, shelf = 0, y + shelf, 0
            uv[faces] = local + (x, y)
            chart[faces] = charts + charts_so_far
            charts_so_far += count
            side = max(side, x + w, y + h)
            x += w
            shelf = max(shelf, h)
        return side, uv, chart, charts_so_far


def _search_density(pack, resolution: int, first: float):
    """The largest density (texels per metre) whose layout fits ``resolution``, within MAX_PACKS packs.

    ``pack(density)`` -> (side, ...). The packed side grows about linearly with the density (plus
    the padding around every chart), so a secant step between a fitting and a failing density
    converges in a few packs. Returns (density, *pack(density)[1:]) or None if nothing fits.
    """
    snug = resolution - max(2, resolution // 100)
    fit = fail = None  # (density, side[, result]) known to fit / not to fit
    density = first
    for tries in range(MAX_PACKS):
        result = pack(density)
        side = result[0]
        if side <= resolution:
            fit = (density, side, result)
            if side >= snug:
                break
        else:
            fail = (density, side)
        if fit is None:
            if tries == 1:  # shrinking did not help: is there any density that fits?
                density = first * MIN_DENSITY_FACTOR
            elif tries == 2:
                return None  # even the smallest density does not fit
            else:
                density = density * min(resolution / side * 0.97, 0.9)
        elif fail is None:
            density = density * resolution / side * 0.995
        else:  # secant between the two, kept inside the bracket
            (d0, s0, _), (d1, s1) = fit, fail
            t = (resolution - 0.5 - s0) / max(s1 - s0, 1e-9)
            density = d0 + (d1 - d0) * float(np.clip(t, 0.1, 0.9))
    if fit is None:
        return None
    return (fit[0], *fit[2][1:])


def _typical_chart_texels(chart: np.ndarray, face_area: np.ndarray, density: float) -> float:
    """The surface, in texels at ``density``, of the chart that holds the median square metre of the
    scene (the area-weighted median chart: many small detail charts do not outvote the walls).
    chart (F,) int32, face_area (F,) float64 square metres (times each object's scale squared)."""
    area = np.bincount(chart, weights=face_area)
    order = np.argsort(area, kind="stable")
    cumulative = np.cumsum(area[order])
    median = order[np.searchsorted(cumulative, 0.5 * cumulative[-1])]
    return float(area[median] * density ** 2)


def _useful_density(layout, chart: np.ndarray, face_area: np.ndarray, resolution: int, padding: int):
    """(density, pack): the least useful density (one texel per metre, or more where the typical
    chart would still get under MIN_USEFUL_TEXELS texels) and the layout at it (side first)."""
    typical_area = _typical_chart_texels(chart, face_area, 1.0)  # square metres
    target = max(1.0, float(np.sqrt(MIN_USEFUL_TEXELS / max(typical_area, 1e-300))))
    return target, layout.pack(target, resolution, padding)


def build_atlas(scene, resolution: int, padding: int = constants.ATLAS_PADDING, lightmap_uv: str = "auto",
                scale_patterns=()) -> Atlas:
    if resolution < 8:
        raise UserError(f"resolution must be at least 8 texels, got {resolution}")
    if lightmap_uv not in LIGHTMAP_UV_MODES:
        raise UserError(f"--lightmap-uv must be one of {', '.join(LIGHTMAP_UV_MODES)}, got {lightmap_uv!r}")
    scales, notes = object_scales(scene, scale_patterns)
    file_objects, uv_source = set(), []
    for o, info in enumerate(scene.objects):
        faces = np.flatnonzero(scene.face_object == o)
        if lightmap_uv == "generate" or not len(faces):
            uv_source.append("generate")
            continue
        if not scene.face_has_uv1[faces].all():
            reason = "has no TEXCOORD_1"
        else:
            reason = check_file_uv(scene.uv1[scene.faces[faces]].astype(np.float64))
        if reason is None:
            file_objects.add(o)
            uv_source.append("file")
        else:
            if lightmap_uv == "file":
                raise UserError(f"--lightmap-uv file: object {info.name!r} {reason}")
            if scene.face_has_uv1[faces].any():
                notes.append(f"object {info.name!r}: {reason}; generating lightmap UVs instead")
            uv_source.append("generate")
    layout = _Layout(scene, scales, file_objects)

    area = float((scene.face_areas * scales[scene.face_object] ** 2).sum())
    if area <= 0:
        raise UserError(f"scene {scene.name!r} has no surface area")
    # First guess: the density at which the scene's (scaled) area fills half the atlas.
    first = resolution * np.sqrt(0.5 / area)
    face_area = scene.face_areas * scales[scene.face_object] ** 2
    last = {}  # the latest pack: the search's last try is the lowest density when nothing fits

    def pack(d):
        last["density"], last["result"] = d, layout.pack(d, resolution, padding)
        return last["result"]

    best = _search_density(pack, resolution, first)
    if best is None:
        lowest = first * MIN_DENSITY_FACTOR
        smallest = last["result"] if last.get("density") == lowest else layout.pack(lowest, resolution, padding)
        # the resolution named is one that fits and is also of use (the check below)
        side = _useful_density(layout, smallest[2], face_area, resolution, padding)[1][0]
        raise UserError(f"the {smallest[3]:,} lightmap charts of scene {scene.name!r} do not fit a "
                        f"{resolution} x {resolution} atlas with {padding} texel{'s' if padding != 1 else ''} of "
                        f"padding even at the lowest texel density; use --resolution {max(smallest[0], side)} or more")
    density, uv_texels, chart, count = best
    typical = _typical_chart_texels(chart, face_area, density)
    if typical < MIN_USEFUL_TEXELS:
        # the charts would shrink into their padding (a lightmap of blurred padding, silently)
        target, useful = _useful_density(layout, chart, face_area, resolution, padding)
        if useful[0] > resolution:
            raise UserError(f"a {resolution} x {resolution} atlas gives scene {scene.name!r} {density:.2g} texels "
                            f"per metre, {typical:.2g} texels to a typical lightmap chart (the charts would shrink "
                            f"into their padding); use --resolution {useful[0]} or more for "
                            + ("one texel per metre" if target == 1.0 else f"{target:.3g} texels per metre"))
        density, (uv_texels, chart, count) = target, useful[1:]  # the search stopped short of this fit
    if (chart < 0).any():
        raise RuntimeError("a triangle got no chart")
    return Atlas(resolution=resolution, uv=(uv_texels / resolution).astype(np.float32), chart=chart,
                 texels_per_unit=float(density), chart_count=int(count), object_scale=scales, uv_source=uv_source,
                 notes=notes)
