"""The scene model every loader produces: one triangle list with its materials and textures.

Units: metres, +z up, right-handed; triangles wind counter-clockwise seen from their front.
Per vertex: position, unit normal, two UV sets (TEXCOORD_0, TEXCOORD_1) and a linear colour
(COLOR_0, white where the file has none). Per face: the object (a node instance of a mesh) and
the material it belongs to, and whether the file gave it a second UV set.

Loaders hand their triangles to :class:`SceneBuilder`, which cleans them the same way for every
format (zero-area and non-finite triangles dropped and counted, missing or broken normals
computed, unreferenced vertices removed) and computes the scene's identity: a hash of what was
loaded, so that a bake or a cache entry can never be used with other geometry or other UVs.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field

import numpy as np

from viewer.errors import UserError

LOADER_VERSION = 2  # bump when a loader's output changes for the same file (part of every identity)
DEGENERATE_HEIGHT_REL = 1e-7  # a triangle whose height is below this fraction of the scene's
#                               diagonal has no area at float32 precision (about 2 ulps at the
#                               scene's extent): it is dropped as zero-area
LIGHTMAP_SCALE_RANGE = (0.01, 100.0)  # allowed per-object texel-density multipliers
WINDING_OPPOSED_FRACTION = 0.9  # an object whose file normals face away from its winding on this
#                                 fraction of its area or more is wound inside out (a warning)

WRAP_MODES = ("repeat", "mirror", "clamp")


@dataclass(frozen=True)
class TextureRef:
    """How a material samples one image: which UV set, the KHR_texture_transform, the wrap modes.

    ``transform`` is the 3x3 affine map applied to the UV set (row-major, uv' = M @ (u, v, 1));
    UVs follow glTF's convention: (0, 0) is the first pixel of the image's first (top) row.
    """

    image: int  # index into Scene.images
    texcoord: int = 0  # 0 or 1
    transform: tuple = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))
    wrap: tuple = ("repeat", "repeat")  # (s, t), each one of WRAP_MODES
    nearest: bool = False  # magnification filter NEAREST (pixel art); otherwise linear

    def identity(self) -> dict:
        return {"image": self.image, "texcoord": self.texcoord, "transform": [list(r) for r in self.transform],
                "wrap": list(self.wrap), "nearest": self.nearest}

    def apply(self, uv: np.ndarray) -> np.ndarray:
        """(n, 2) UVs of this reference's set -> (n, 2) float64 transformed UVs."""
        m = np.asarray(self.transform, dtype=np.float64)
        uv = np.asarray(uv, dtype=np.float64)
        return uv @ m[:2, :2].T + m[:2, 2]


@dataclass
class Material:
    """A glTF metallic-roughness material, reduced to what lightmaps need (linear values)."""

    name: str
    base_color: tuple = (1.0, 1.0, 1.0, 1.0)  # baseColorFactor, linear RGBA
    base_color_texture: TextureRef | None = None
    emissive: tuple = (0.0, 0.0, 0.0)  # emissiveFactor x KHR_materials_emissive_strength, linear
    emissive_texture: TextureRef | None = None
    double_sided: bool = False
    alpha_mode: str = "OPAQUE"

    def identity(self) -> dict:
        tex = lambda t: t.identity() if t else None  # noqa: E731
        return {"base_color": [float(c) for c in self.base_color], "base_color_texture": tex(self.base_color_texture),
                "emissive": [float(c) for c in self.emissive], "emissive_texture": tex(self.emissive_texture)}


@dataclass
class SceneImage:
    """A decoded texture image: (H, W, 4) uint8 RGBA as stored (colour channels sRGB-encoded)."""

    name: str
    pixels: np.ndarray
    digest: str  # SHA-256 of the encoded bytes it was decoded from


@dataclass
class ObjectInfo:
    """One instance of a mesh in the scene (a glTF node with a mesh, an OBJ group, a built-in box)."""

    name: str  # node name
    mesh: str  # mesh name
    lightmap_scale: float | None = None  # from the file (a node's extras.lightmap_scale), None if unset
    back: bool = False  # the back-facing twin of a double-sided object's triangles (its own lightmap block)


@dataclass
class LoadReport:
    """What cleaning and loading dropped or skipped; printed on stderr and kept in the bake's meta."""

    triangles_in: int = 0
    dropped_degenerate: int = 0  # zero-area triangles (to float32 precision)
    dropped_nonfinite: int = 0  # triangles with a corner that is not finite after the node transforms
    skipped_primitives: dict = field(default_factory=dict)  # topology name -> primitives skipped
    normals_computed: int = 0  # vertices whose normal was missing or broken in the file
    double_sided_copies: int = 0  # back-facing copies of the triangles of double-sided materials
    warnings: list = field(default_factory=list)

    def as_dict(self) -> dict:
        return {"triangles_in": self.triangles_in, "dropped_degenerate": self.dropped_degenerate,
                "dropped_nonfinite": self.dropped_nonfinite, "skipped_primitives": dict(self.skipped_primitives),
                "normals_computed": self.normals_computed, "double_sided_copies": self.double_sided_copies,
                "warnings": list(self.warnings)}

    def lines(self, name: str) -> list[str]:
        """One-line notes for stderr (nothing when the file was clean)."""
        out = []
        if self.dropped_degenerate or self.dropped_nonfinite:
            out.append(f"{name}: dropped {self.dropped_degenerate:,} zero-area and {self.dropped_nonfinite:,} "
                       f"non-finite triangles of {self.triangles_in:,}")
        for topology, count in sorted(self.skipped_primitives.items()):
            out.append(f"{name}: skipped {count:,} {topology} primitive{'s' if count != 1 else ''} (not triangles)")
        out.extend(f"{name}: {w}" for w in self.warnings)
        return out


@dataclass
class CameraHint:
    """A scene's own opening view (the built-in scenes have one; files are framed from their bounds)."""

    target: tuple
    distance: float
    yaw_deg: float
    pitch_deg: float


@dataclass
class Scene:
    """All objects of a scene merged into one triangle list (see the module docstring).

    positions (V, 3) float32; faces (F, 3) int32; normals (V, 3) float32 unit; uv0, uv1 (V, 2)
    float32; colour (V, 4) float32 linear; face_object, face_material (F,) int32; face_has_uv1 (F,)
    bool. ``source`` says where it came from ("builtin:thesis-room", "file:/path/level.glb");
    ``identity`` is the hash of what was loaded (module docstring).
    """

    name: str
    positions: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    uv0: np.ndarray
    uv1: np.ndarray
    colour: np.ndarray
    face_object: np.ndarray
    face_material: np.ndarray
    face_has_uv1: np.ndarray
    objects: list
    materials: list
    images: list
    source: str
    identity: str
    up: str = "z"
    report: LoadReport = field(default_factory=LoadReport)
    view: CameraHint | None = None

    @property
    def object_names(self) -> list[str]:
        return [o.name for o in self.objects]

    @property
    def triangles(self) -> np.ndarray:
        """(F, 3, 3) float64 corner positions."""
        return self.positions[self.faces].astype(np.float64)

    @property
    def face_normals(self) -> np.ndarray:
        """(F, 3) float64 unit geometric normals (from the winding)."""
        t = self.triangles
        n = np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])
        length = np.linalg.norm(n, axis=1, keepdims=True)
        return n / np.maximum(length, 1e-30)

    @property
    def face_areas(self) -> np.ndarray:
        """(F,) float64 triangle areas, square metres."""
        t = self.triangles
        return 0.5 * np.linalg.norm(np.cross(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0]), axis=1)

    @property
    def bounds(self) -> np.ndarray:
        """(2, 3) float64: min and max corner."""
        p = self.positions.astype(np.float64)
        return np.stack([p.min(axis=0), p.max(axis=0)])

    @property
    def diagonal(self) -> float:
        b = self.bounds
        return float(np.linalg.norm(b[1] - b[0]))

    @property
    def textured(self) -> bool:
        return any(m.base_color_texture is not None for m in self.materials)

    def object_faces(self, name: str) -> np.ndarray:
        """Indices of the faces of object ``name``."""
        return np.flatnonzero(self.face_object == self.object_names.index(name))

    def vertex_albedo(self) -> np.ndarray:
        """(V, 3) float32 linear albedo factor of each vertex: its material's baseColorFactor x COLOR_0.

        Every vertex belongs to faces of one material (loaders never share vertices between
        primitives); the base-colour texture, where there is one, multiplies this per fragment.
        """
        factor = np.asarray([m.base_color[:3] for m in self.materials], dtype=np.float32)
        vertex_material = np.zeros(len(self.positions), dtype=np.int64)
        vertex_material[self.faces.reshape(-1)] = np.repeat(self.face_material, 3)
        return factor[vertex_material] * self.colour[:, :3]

    def base_color_uv(self) -> np.ndarray:
        """(V, 2) float32: per vertex, the UV its material's base-colour texture is sampled with
        (the texture's UV set with its KHR_texture_transform applied); zeros for untextured ones."""
        out = np.zeros((len(self.positions), 2), dtype=np.float64)
        vertex_material = np.full(len(self.positions), -1, dtype=np.int64)
        vertex_material[self.faces.reshape(-1)] = np.repeat(self.face_material, 3)
        for index, material in enumerate(self.materials):
            ref = material.base_color_texture
            if ref is None:
                continue
            sel = vertex_material == index
            out[sel] = ref.apply((self.uv1 if ref.texcoord == 1 else self.uv0)[sel])
        return out.astype(np.float32)

    def summary(self) -> dict:
        """What the bake's meta records about the scene."""
        b = self.bounds
        return {"triangles": int(len(self.faces)), "vertices": int(len(self.positions)),
                "objects": len(self.objects), "materials": len(self.materials), "images": len(self.images),
                "textured_materials": sum(m.base_color_texture is not None for m in self.materials),
                "bounds_m": [[float(v) for v in b[0]], [float(v) for v in b[1]]], "up": self.up,
                "load": self.report.as_dict()}


# --- building and cleaning ----------------------------------------------------------------

@dataclass
class _Part:
    obj: int
    material: int
    positions: np.ndarray  # (V, 3) float64, world space, z up
    faces: np.ndarray  # (F, 3) int64 into positions
    normals: np.ndarray | None  # (V, 3) float64 world space, or None
    uv0: np.ndarray | None
    uv1: np.ndarray | None
    colour: np.ndarray | None  # (V, 4) linear


class SceneBuilder:
    """Collects triangles from a loader and turns them into a clean :class:`Scene`.

    ``missing_normals``: "flat" (glTF 2.0, section 3.7.2.1: clients MUST compute flat normals
    where a primitive has none) or "smooth" (OBJ, PLY: area-weighted vertex normals).
    """

    def __init__(self, name: str, source: str, up: str, options: dict | None = None,
                 missing_normals: str = "smooth"):
        self.name, self.source, self.up = name, source, up
        self.options = dict(options or {})
        self.missing_normals = missing_normals
        self.objects: list[ObjectInfo] = []
        self.materials: list[Material] = []
        self.images: list[SceneImage] = []
        self.report = LoadReport()
        self.view: CameraHint | None = None
        self._parts: list[_Part] = []
        self._back_of: dict[int, int] = {}  # object -> its back-facing twin (double-sided materials)

    def add_object(self, info: ObjectInfo) -> int:
        self.objects.append(info)
        return len(self.objects) - 1

    def add_material(self, material: Material) -> int:
        self.materials.append(material)
        return len(self.materials) - 1

    def add_image(self, image: SceneImage) -> int:
        self.images.append(image)
        return len(self.images) - 1

    def warn(self, text: str) -> None:
        self.report.warnings.append(text)

    def add_triangles(self, obj: int, material: int, positions, faces, normals=None, uv0=None, uv1=None,
                      colour=None) -> None:
        """Triangles of one primitive, already in world space (metres, z up)."""
        faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        self.report.triangles_in += len(faces)
        if len(faces) == 0:
            return
        as64 = lambda a: None if a is None else np.asarray(a, dtype=np.float64)  # noqa: E731
        part = _Part(obj, material, as64(positions), faces, as64(normals), as64(uv0), as64(uv1), as64(colour))
        self._parts.append(part)
        if self.materials[material].double_sided:
            # Both sides get light of their own: a back copy with the winding and normals reversed
            # (its own vertices, so smooth normals of the two sides never average to zero), in a twin
            # object of its own, so that a TEXCOORD_1 layout serves both sides, each in its own block.
            self.report.double_sided_copies += len(faces)
            if obj not in self._back_of:
                front = self.objects[obj]
                self._back_of[obj] = self.add_object(ObjectInfo(front.name, front.mesh, front.lightmap_scale, back=True))
            back = _Part(self._back_of[obj], material, part.positions, faces[:, [0, 2, 1]],
                         None if part.normals is None else -part.normals, part.uv0, part.uv1, part.colour)
            self._parts.append(back)

    def build(self) -> Scene:
        parts = self._parts
        if not parts:
            raise UserError(f"scene {self.source_label} contains no triangles")
        if not self.materials:
            self.add_material(Material("default"))
        # The degenerate threshold is relative to the whole scene's size.
        finite = [p.positions[np.isfinite(p.positions).all(axis=1)] for p in parts]
        finite = [f for f in finite if len(f)]
        if not finite:
            raise UserError(f"scene {self.source_label} has no finite vertex positions")
        lo = np.min([f.min(axis=0) for f in finite], axis=0)
        hi = np.max([f.max(axis=0) for f in finite], axis=0)
        min_height = DEGENERATE_HEIGHT_REL * float(np.linalg.norm(hi - lo))
        self._winding = {}
        pieces = [self._clean(p, min_height) for p in parts]
        pieces = [p for p in pieces if p is not None]
        self._winding_warning()
        if not pieces:
            raise UserError(f"scene {self.source_label} has no triangles left after dropping "
                            f"{self.report.dropped_degenerate:,} zero-area and {self.report.dropped_nonfinite:,} "
                            "non-finite ones")
        offset = 0
        cols = {k: [] for k in ("positions", "faces", "normals", "uv0", "uv1", "colour", "face_object",
                                "face_material", "face_has_uv1")}
        for piece in pieces:
            for k, v in piece.items():
                cols[k].append(v + offset if k == "faces" else v)
            offset += len(piece["positions"])
        arrays = {k: np.concatenate(v) for k, v in cols.items()}
        scene = Scene(
            name=self.name,
            positions=arrays["positions"].astype(np.float32),
            faces=arrays["faces"].astype(np.int32),
            normals=arrays["normals"].astype(np.float32),
            uv0=arrays["uv0"].astype(np.float32),
            uv1=arrays["uv1"].astype(np.float32),
            colour=arrays["colour"].astype(np.float32),
            face_object=arrays["face_object"].astype(np.int32),
            face_material=arrays["face_material"].astype(np.int32),
            face_has_uv1=arrays["face_has_uv1"].astype(bool),
            objects=self.objects, materials=self.materials, images=self.images,
            source=self.source, identity="", up=self.up, report=self.report, view=self.view,
        )
        scene.identity = scene_identity(scene, self.options)
        return scene

    def _winding_check(self, p: _Part, faces: np.ndarray, cross: np.ndarray) -> None:
        """Adds to the object's area whose file normals face away from its winding's front (the
        corners' normals summed, against the face's counter-clockwise normal). faces (F, 3), cross
        (F, 3): the kept triangles and their winding's cross products (twice the area)."""
        with np.errstate(invalid="ignore", over="ignore"):
            given = p.normals[faces].sum(axis=1)
            dot = (given * cross).sum(axis=1)
        area = 0.5 * np.linalg.norm(cross, axis=1)
        judged = np.isfinite(dot) & (dot != 0)
        opposed, total = self._winding.get(p.obj, (0.0, 0.0))
        self._winding[p.obj] = (opposed + float(area[judged & (dot < 0)].sum()), total + float(area[judged].sum()))

    def _winding_warning(self) -> None:
        """One line when objects wind against their normals nearly everywhere: the bake lights
        their winding's front, which is then the inside (nearly black from where one looks)."""
        # a double-sided object's two sides are both baked (its twin is the other side)
        single = {o: v for o, v in self._winding.items()
                  if v[1] > 0 and not self.objects[o].back and o not in self._back_of}
        flipped = [o for o, (opposed, total) in single.items() if opposed >= WINDING_OPPOSED_FRACTION * total]
        if not flipped:
            return
        names = ", ".join(repr(self.objects[o].name) for o in flipped[:3]) + (", ..." if len(flipped) > 3 else "")
        fronts = len(single)
        self.warn(f"{len(flipped):,} of {fronts:,} objects ({names}) wind clockwise as seen from the side their "
                  "normals face, so dynlight bakes their other side, the inside (it looks nearly black): "
                  "flip their faces in the file (e.g. Blender: Mesh > Normals > Flip, or Recalculate Outside "
                  "for a closed mesh, then export again) or make their materials double-sided")

    @property
    def source_label(self) -> str:
        return "file " + self.source.split(":", 1)[-1] if self.source.startswith("file:") else repr(self.name)

    def _clean(self, p: _Part, min_height: float):
        faces, pos = p.faces, p.positions
        if faces.min() < 0 or faces.max() >= len(pos):
            raise UserError(f"scene {self.source_label}: a primitive's indices point past its {len(pos)} vertices")
        # judged as stored (float32): a corner beyond float32's range is not finite, and corners
        # that coincide once rounded make a triangle with no area
        with np.errstate(over="ignore"):
            tri = pos.astype(np.float32).astype(np.float64)[faces]
        ok = np.isfinite(tri).all(axis=(1, 2))
        self.report.dropped_nonfinite += int((~ok).sum())
        with np.errstate(invalid="ignore", over="ignore"):
            cross = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
            twice_area = np.linalg.norm(cross, axis=1)
            edges = np.stack([np.linalg.norm(tri[:, (i + 1) % 3] - tri[:, i], axis=1) for i in range(3)], axis=1)
            height = twice_area / np.maximum(edges.max(axis=1), 1e-300)
        degenerate = ok & ~(height > min_height)
        self.report.dropped_degenerate += int(degenerate.sum())
        keep = ok & ~degenerate
        if not keep.any():
            return None
        faces, cross = faces[keep], cross[keep]
        if p.normals is not None:
            self._winding_check(p, faces, cross)

        normals = p.normals
        if normals is None and self.missing_normals == "flat":
            # un-index: every corner gets its face's normal
            corner = faces.reshape(-1)
            pick = lambda a: None if a is None else a[corner]  # noqa: E731
            pos, uv0, uv1, colour = pos[corner], pick(p.uv0), pick(p.uv1), pick(p.colour)
            unit = cross / np.linalg.norm(cross, axis=1, keepdims=True)
            normals = np.repeat(unit, 3, axis=0)
            faces = np.arange(len(corner), dtype=np.int64).reshape(-1, 3)
            self.report.normals_computed += len(corner)
        else:
            # drop vertices no kept face uses
            used, inverse = np.unique(faces.reshape(-1), return_inverse=True)
            faces = inverse.reshape(-1, 3)
            pos = pos[used]
            uv0 = None if p.uv0 is None else p.uv0[used]
            uv1 = None if p.uv1 is None else p.uv1[used]
            colour = None if p.colour is None else p.colour[used]
            normals = None if normals is None else normals[used]
            # area-weighted vertex normals (|cross| = 2 area, so the sum weights by area)
            smooth = np.zeros_like(pos)
            for i in range(3):
                np.add.at(smooth, faces[:, i], cross)
            smooth /= np.maximum(np.linalg.norm(smooth, axis=1, keepdims=True), 1e-300)
            if normals is None:
                normals = smooth
                self.report.normals_computed += len(pos)
            else:
                with np.errstate(invalid="ignore", over="ignore"):
                    length = np.linalg.norm(normals, axis=1)
                broken = ~np.isfinite(normals).all(axis=1) | ~(length > 1e-6)
                normals = normals / np.where(broken, 1.0, length)[:, None]
                normals[broken] = smooth[broken]
                self.report.normals_computed += int(broken.sum())
        v, f = len(pos), len(faces)

        def fill(a, n, value):  # missing or non-finite attribute values -> the default
            if a is None:
                return np.full((v, n), value)
            a = np.where(np.isfinite(a), a, value)
            if a.shape[1] < n:
                a = np.hstack([a, np.full((v, n - a.shape[1]), value)])
            return a[:, :n]

        return {
            "positions": pos, "faces": faces, "normals": normals,
            "uv0": fill(uv0, 2, 0.0), "uv1": fill(uv1, 2, 0.0), "colour": fill(colour, 4, 1.0),
            "face_object": np.full(f, p.obj), "face_material": np.full(f, p.material),
            "face_has_uv1": np.full(f, p.uv1 is not None and bool(np.isfinite(p.uv1).all())),
        }


def scene_identity(scene: Scene, options: dict) -> str:
    """SHA-256 of what was loaded: geometry, UVs, colours, materials, image bytes, objects, the
    loader's version and options. Two scenes with the same identity bake to the same bytes."""
    h = hashlib.sha256()
    header = {
        "loader": LOADER_VERSION,
        "options": options,
        "up": scene.up,
        "objects": [[o.name, o.mesh, o.lightmap_scale, o.back] for o in scene.objects],
        "materials": [m.identity() for m in scene.materials],
        "images": [[i.digest, list(i.pixels.shape)] for i in scene.images],
    }
    h.update(json.dumps(header, sort_keys=True).encode())
    for a in (scene.positions, scene.faces, scene.normals, scene.uv0, scene.uv1, scene.colour, scene.face_object,
              scene.face_material, scene.face_has_uv1):
        h.update(np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def subdivide(scene: Scene, uv: np.ndarray, level: int) -> tuple[Scene, np.ndarray]:
    """Split every triangle into level^2 smaller ones, every vertex attribute and the lightmap UVs alike.

    The surfaces (and so the bake) stay exactly the same; only the polygon count grows, by
    level^2 (benchmarks of polygon scaling). uv (F, 3, 2) -> (F * level^2, 3, 2).
    """
    s = int(level)
    if s < 1:
        raise ValueError("level must be >= 1")
    corners = []  # barycentric weights of each small triangle's corners, (s*s, 3, 3)
    for i in range(s):
        for j in range(s - i):
            a, b, c = (i, j), (i + 1, j), (i, j + 1)
            corners.append([a, b, c])
            if i + j < s - 1:
                corners.append([(i + 1, j), (i + 1, j + 1), (i, j + 1)])
    ij = np.asarray(corners, dtype=np.float64) / s  # (s*s, 3, 2): weights of corners 1 and 2
    w = np.concatenate([1.0 - ij.sum(axis=2, keepdims=True), ij], axis=2)  # (s*s, 3, 3)

    def split(per_vertex):
        corner_values = per_vertex[scene.faces].astype(np.float64)  # (F, 3, C)
        return np.einsum("tcw,fwd->ftcd", w, corner_values).reshape(-1, per_vertex.shape[1])

    normals = split(scene.normals)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-30)
    new_uv = np.einsum("tcw,fwd->ftcd", w, uv.astype(np.float64)).reshape(-1, 3, 2)
    count = len(new_uv)
    repeat = lambda a: np.repeat(a, s * s)  # noqa: E731
    out = Scene(
        name=f"{scene.name}x{s * s}",
        positions=split(scene.positions).astype(np.float32),
        faces=np.arange(count * 3, dtype=np.int32).reshape(-1, 3),
        normals=normals.astype(np.float32),
        uv0=split(scene.uv0).astype(np.float32), uv1=split(scene.uv1).astype(np.float32),
        colour=split(scene.colour).astype(np.float32),
        face_object=repeat(scene.face_object), face_material=repeat(scene.face_material),
        face_has_uv1=repeat(scene.face_has_uv1),
        objects=list(scene.objects), materials=list(scene.materials), images=list(scene.images),
        source=f"{scene.source}/subdivided{s}", identity="", up=scene.up, report=scene.report, view=scene.view,
    )
    out.identity = scene_identity(out, {"subdivided_from": scene.identity, "level": s})
    return out, new_uv.astype(np.float32)
