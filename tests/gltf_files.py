"""glTF files made in the tests, independently of dynlight's own writer.

``raw_gltf`` packs numpy arrays into one buffer and writes the JSON by hand, so a test controls
every accessor detail (strides, sparse, missing buffer views); ``textured_level`` builds a
small level with pygltflib: a node hierarchy with known transforms, +Y up, a base-colour
texture, a TEXCOORD_1 set and a zero-area triangle.
"""

from __future__ import annotations

import base64
import io
import json
from pathlib import Path

import numpy as np

FLOAT, UINT, USHORT, UBYTE = 5126, 5125, 5123, 5121
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963


class RawGltf:
    """Builds glTF JSON and one binary buffer by hand."""

    def __init__(self):
        self.blob = bytearray()
        self.doc = {"asset": {"version": "2.0", "generator": "dynlight tests"}, "accessors": [], "bufferViews": [],
                    "meshes": [], "nodes": [], "scenes": [{"nodes": []}], "scene": 0}

    def view(self, data: bytes, stride: int | None = None, target: int | None = None) -> int:
        while len(self.blob) % 4:
            self.blob.append(0)
        v = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": len(data)}
        if stride:
            v["byteStride"] = stride
        if target:
            v["target"] = target
        self.blob.extend(data)
        self.doc["bufferViews"].append(v)
        return len(self.doc["bufferViews"]) - 1

    def accessor(self, array=None, kind="VEC3", component=FLOAT, view=None, offset=0, count=None, **extra) -> int:
        """An accessor of ``array`` (its own packed view) or into an existing ``view``."""
        a = {"componentType": component, "type": kind}
        if array is not None:
            array = np.ascontiguousarray(array)
            view = self.view(array.tobytes())
            count = len(array)
            if kind == "VEC3" and component == FLOAT:
                a["min"] = [float(v) for v in array.reshape(count, -1).min(axis=0)]
                a["max"] = [float(v) for v in array.reshape(count, -1).max(axis=0)]
        if view is not None:
            a["bufferView"] = view
        if offset:
            a["byteOffset"] = offset
        a["count"] = int(count)
        a.update(extra)
        self.doc["accessors"].append(a)
        return len(self.doc["accessors"]) - 1

    def mesh(self, primitives, name=None) -> int:
        m = {"primitives": primitives}
        if name:
            m["name"] = name
        self.doc["meshes"].append(m)
        return len(self.doc["meshes"]) - 1

    def node(self, root=True, **fields) -> int:
        self.doc["nodes"].append(fields)
        index = len(self.doc["nodes"]) - 1
        if root:
            self.doc["scenes"][0]["nodes"].append(index)
        return index

    def write(self, path: Path, embed: bool = False) -> Path:
        """``path``.gltf with the buffer beside it (``name.bin``) or embedded as a data URI."""
        path = Path(path)
        while len(self.blob) % 4:
            self.blob.append(0)
        doc = json.loads(json.dumps(self.doc))
        if embed:
            uri = "data:application/octet-stream;base64," + base64.b64encode(bytes(self.blob)).decode()
        else:
            uri = path.with_suffix(".bin").name
            path.with_suffix(".bin").write_bytes(bytes(self.blob))
        doc["buffers"] = [{"byteLength": len(self.blob), "uri": uri}]
        path.write_text(json.dumps(doc))
        return path


def quad_xz(size: float, y: float = 0.0):
    """A square in glTF's ground plane (y up), counter-clockwise seen from above: (4, 3), (2, 3)."""
    h = size / 2
    positions = np.array([[-h, y, h], [h, y, h], [h, y, -h], [-h, y, -h]], np.float32)
    return positions, np.array([[0, 1, 2], [0, 2, 3]], np.uint32)


def box_mesh():
    """A flat-shaded box [-0.5, 0.5] x [0, 1] x [-0.5, 0.5] (glTF axes): positions, normals (24, 3), faces (12, 3)."""
    corners, normals, faces = [], [], []
    for axis in range(3):
        for sign in (1.0, -1.0):
            n = np.zeros(3)
            n[axis] = sign
            u = np.zeros(3)
            u[(axis + 1) % 3] = 1.0
            v = np.cross(n, u)
            centre = np.array([0.0, 0.5, 0.0]) + 0.5 * n
            base = len(corners)
            for du, dv in ((-1, -1), (1, -1), (1, 1), (-1, 1)):
                corners.append(centre + 0.5 * du * u + 0.5 * dv * v)
                normals.append(n)
            faces += [[base, base + 1, base + 2], [base, base + 2, base + 3]]
    return np.array(corners, np.float32), np.array(normals, np.float32), np.array(faces, np.uint32)


def cell_colour(row, col):
    """sRGB codes of cell (row, col) of cells_png: red grows with the column, blue with the row, so
    a swapped, mirrored or turned texture shows."""
    row, col = np.broadcast_arrays(np.asarray(row), np.asarray(col))
    return np.stack([40 + 60 * col, np.full(col.shape, 20), 40 + 60 * row], axis=-1)


def cells_png(cells: int = 4, pixels_per_cell: int = 8) -> bytes:
    """cells x cells blocks of pixels_per_cell pixels, coloured by cell_colour (row 0 at the image's top)."""
    from PIL import Image

    i = np.arange(cells * pixels_per_cell) // pixels_per_cell
    rgb = cell_colour(i[:, None], i[None, :]).astype(np.uint8)
    out = io.BytesIO()
    Image.fromarray(rgb).save(out, format="PNG")
    return out.getvalue()


FLOOR_SIZE = 8.0  # metres
FLOOR_LIGHTMAP_UV = (0.1, 0.9)  # the floor's TEXCOORD_1 spans this square
PARENT_TRANSLATION = (2.0, 0.0, -3.0)  # glTF axes
PARENT_ROTATION_Y_DEG = 90.0
CHILD_SCALE = (1.0, 2.0, 3.0)


def textured_level(path: Path, image_uri: str | None = None, glb: bool = False, double_sided: bool = False) -> Path:
    """A small level built with pygltflib (a tool other than dynlight):

    * ``floor``: an 8 m square in the glTF ground plane (normal +Y), TEXCOORD_0 spanning the
      cells texture (cells_png) once, TEXCOORD_1 spanning FLOOR_LIGHTMAP_UV, the texture embedded in
      the buffer (or at ``image_uri``);
    * ``group`` (translation PARENT_TRANSLATION, a rotation of PARENT_ROTATION_Y_DEG about +Y)
      with a child ``pillar`` (scale CHILD_SCALE) instancing ``box``;
    * ``mirror``: the same box at scale (-1, 1, 1), translated to x = -2;
    * ``sliver``: a primitive of two triangles, one of them with zero area;
    * ``double_sided``: the floor's material is double-sided (its triangles get back-facing twins).
    """
    import pygltflib as g

    blob = bytearray()

    def put(array: np.ndarray | bytes, target=None) -> int:
        while len(blob) % 4:
            blob.append(0)
        data = array if isinstance(array, bytes) else np.ascontiguousarray(array).tobytes()
        views.append(g.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(data), target=target))
        blob.extend(data)
        return len(views) - 1

    views, accessors = [], []

    def acc(array: np.ndarray, kind: str, component=g.FLOAT, target=g.ARRAY_BUFFER) -> int:
        view = put(array, target)
        a = g.Accessor(bufferView=view, componentType=component, count=len(array), type=kind)
        if kind == g.VEC3:
            a.min = [float(v) for v in array.min(axis=0)]
            a.max = [float(v) for v in array.max(axis=0)]
        accessors.append(a)
        return len(accessors) - 1

    fp, ff = quad_xz(FLOOR_SIZE)
    uv0 = np.array([[0, 1], [1, 1], [1, 0], [0, 0]], np.float32)  # image top (v = 0) at -z: the far side
    lo, hi = FLOOR_LIGHTMAP_UV
    uv1 = lo + (hi - lo) * uv0
    floor_prim = g.Primitive(attributes=g.Attributes(
        POSITION=acc(fp, g.VEC3), NORMAL=acc(np.tile([0, 1, 0], (4, 1)).astype(np.float32), g.VEC3),
        TEXCOORD_0=acc(uv0, g.VEC2), TEXCOORD_1=acc(uv1, g.VEC2)),
        indices=acc(ff.reshape(-1), g.SCALAR, g.UNSIGNED_INT, g.ELEMENT_ARRAY_BUFFER), material=0)
    bp, bn, bf = box_mesh()
    box_prim = g.Primitive(attributes=g.Attributes(POSITION=acc(bp, g.VEC3), NORMAL=acc(bn, g.VEC3)),
                           indices=acc(bf.reshape(-1), g.SCALAR, g.UNSIGNED_INT, g.ELEMENT_ARRAY_BUFFER), material=1)
    sliver = np.array([[5, 0, 5], [6, 0, 5], [5.5, 0, 4], [7, 0, 5], [8, 0, 5], [9, 0, 5]], np.float32)  # 2nd collinear
    sliver_prim = g.Primitive(attributes=g.Attributes(POSITION=acc(sliver, g.VEC3)), material=1)

    png = cells_png()
    images = [g.Image(uri=image_uri)] if image_uri else [g.Image(bufferView=put(png), mimeType="image/png")]
    gltf = g.GLTF2(
        asset=g.Asset(version="2.0", generator="pygltflib (dynlight tests)"),
        scene=0,
        scenes=[g.Scene(nodes=[0, 1, 3, 4])],
        nodes=[
            g.Node(name="floor", mesh=0),
            g.Node(name="group", translation=list(PARENT_TRANSLATION),
                   rotation=[0.0, float(np.sin(np.deg2rad(PARENT_ROTATION_Y_DEG) / 2)), 0.0,
                             float(np.cos(np.deg2rad(PARENT_ROTATION_Y_DEG) / 2))], children=[2]),
            g.Node(name="pillar", mesh=1, scale=list(CHILD_SCALE)),
            g.Node(name="mirror", mesh=1, scale=[-1.0, 1.0, 1.0], translation=[-2.0, 0.0, 0.0]),
            g.Node(name="sliver", mesh=2),
        ],
        meshes=[g.Mesh(name="floor", primitives=[floor_prim]), g.Mesh(name="box", primitives=[box_prim]),
                g.Mesh(name="sliver", primitives=[sliver_prim])],
        materials=[
            g.Material(name="cells", doubleSided=double_sided, pbrMetallicRoughness=g.PbrMetallicRoughness(
                baseColorTexture=g.TextureInfo(index=0), metallicFactor=0.0)),
            g.Material(name="grey", pbrMetallicRoughness=g.PbrMetallicRoughness(
                baseColorFactor=[0.5, 0.5, 0.5, 1.0], metallicFactor=0.0)),
        ],
        textures=[g.Texture(source=0, sampler=0)],
        samplers=[g.Sampler(magFilter=9728, minFilter=9728, wrapS=33071, wrapT=33071)],  # nearest, clamp
        images=images,
        accessors=accessors,
        bufferViews=views,
        buffers=[g.Buffer(byteLength=len(blob))],
    )
    path = Path(path)
    if glb:
        gltf.set_binary_blob(bytes(blob))
        gltf.save_binary(str(path))
    else:
        gltf.buffers[0].uri = path.with_suffix(".bin").name
        path.with_suffix(".bin").write_bytes(bytes(blob))
        gltf.save_json(str(path))
    return path


def bumpy_sphere(triangles: int, radius: float = 2.0, bump: float = 0.08, seed: int = 0):
    """A geodesic sphere (an icosahedron, each face cut into k x k triangles) of about ``triangles``
    triangles, its radius displaced by a sum of random waves: a finely tessellated, curved model that
    xatlas must cut into many charts, as a scanned statue.

    Returns positions (V, 3) float32 (metres) and faces (F, 3) uint32, counter-clockwise seen from outside."""
    k = max(1, int(round(np.sqrt(triangles / 20))))
    t = (1 + np.sqrt(5)) / 2
    ico = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
                    [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], dtype=np.float64)
    tris = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
                     [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5],
                     [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    # the lattice points (i, j) of one face, i + j <= k, and its k^2 small triangles
    ii, jj = [a.reshape(-1) for a in np.meshgrid(np.arange(k + 1), np.arange(k + 1), indexing="ij")]
    keep = ii + jj <= k
    ii, jj = ii[keep], jj[keep]
    index = -np.ones((k + 1, k + 1), dtype=np.int64)
    index[ii, jj] = np.arange(len(ii))
    up = [(index[a, b], index[a + 1, b], index[a, b + 1]) for a in range(k) for b in range(k - a)]
    down = [(index[a + 1, b], index[a + 1, b + 1], index[a, b + 1]) for a in range(k) for b in range(k - a - 1)]
    local = np.array(up + down, dtype=np.int64)
    points, faces = [], []
    for f in tris:
        a, b, c = ico[f]
        points.append(a + np.outer(ii / k, b - a) + np.outer(jj / k, c - a))
        faces.append(local + len(ii) * len(faces))
    points, faces = np.concatenate(points), np.concatenate(faces)
    unit = points / np.linalg.norm(points, axis=1, keepdims=True)
    _, first, inverse = np.unique(np.round(unit, 9), axis=0, return_index=True, return_inverse=True)
    unit, faces = unit[first], inverse.reshape(-1)[faces]
    rng = np.random.default_rng(seed)
    r = np.full(len(unit), radius)
    for _ in range(12):  # waves along random directions, 2 to 14 periods round the sphere
        d = rng.normal(size=3)
        r += bump * radius / 12 * np.sin(rng.uniform(2, 14) * np.arcsin(np.clip(unit @ (d / np.linalg.norm(d)), -1, 1))
                                         + rng.uniform(0, 2 * np.pi))
    positions = unit * r[:, None]
    centre = positions[faces].mean(axis=1)
    n = np.cross(positions[faces[:, 1]] - positions[faces[:, 0]], positions[faces[:, 2]] - positions[faces[:, 0]])
    faces = np.where(((n * centre).sum(axis=1) < 0)[:, None], faces[:, [0, 2, 1]], faces)
    return positions.astype(np.float32), faces.astype(np.uint32)


def mesh_gltf(path: Path, positions: np.ndarray, faces: np.ndarray, name: str = "model") -> Path:
    """One mesh, one node: a plain glTF of the given triangles (normals left to the loader)."""
    g = RawGltf()
    pos = g.accessor(positions.astype(np.float32))
    idx = g.accessor(faces.astype(np.uint32).reshape(-1), kind="SCALAR", component=UINT)
    g.node(mesh=g.mesh([{"attributes": {"POSITION": pos}, "indices": idx}], name=name), name=name)
    return g.write(path)
