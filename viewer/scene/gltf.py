"""glTF 2.0 (``.gltf`` + buffers, ``.glb``), read and written by dynlight itself, to the spec.

Reading covers what a level needs (section numbers of the glTF 2.0 specification):

* buffers from the GLB BIN chunk, ``data:`` URIs and files beside the ``.gltf`` (5.10);
* accessors of every component type, normalized integers (3.6.2), byte strides (3.6.2.4),
  matrix column padding, accessors without a buffer view (zeros) and sparse substitution
  (3.6.2.3);
* indexed and non-indexed primitives; triangles, triangle strips and fans; points and lines
  are skipped and counted (3.7.2.1); morph targets at the mesh's or node's weights (3.7.2.2);
  skinned meshes in their bind pose (3.7.3);
* the node hierarchy with matrices or TRS, a mesh instanced by several nodes or by
  ``EXT_mesh_gpu_instancing`` (each instance baked as geometry of its own), mirrored
  transforms (negative determinant: the winding flips, 3.7.4), normals by the inverse transpose;
* missing normals: flat normals, as clients MUST compute them (3.7.2.1);
* materials: baseColorFactor x baseColorTexture x COLOR_0, the texture's UV set, sampler wrap
  modes and ``KHR_texture_transform``; images from URIs or buffer views, ``EXT_texture_webp``
  preferred where present; emissiveFactor / emissiveTexture with
  ``KHR_materials_emissive_strength``; a missing or unreadable image is a warning;
* +Y up (3.4) converted to dynlight's +Z up after the node transforms: (x, y, z) -> (x, -z, y).

Writing (``write_glb``) produces a +Y-up GLB of plain triangle meshes with base colour factors,
so that exporting and loading round-trips exactly.
"""

from __future__ import annotations

import base64
import hashlib
import io
import json
import struct
from pathlib import Path
from urllib.parse import unquote, unquote_to_bytes

import numpy as np

from viewer.errors import UserError, first_line
from viewer.scene.format import SceneFormat
from viewer.scene.model import Material, ObjectInfo, SceneBuilder, SceneImage, TextureRef, LIGHTMAP_SCALE_RANGE

GLB_MAGIC = b"glTF"
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942

COMPONENT_TYPES = {  # componentType -> (numpy dtype, normalization divisor or None)
    5120: (np.dtype("i1"), 127.0),
    5121: (np.dtype("u1"), 255.0),
    5122: (np.dtype("<i2"), 32767.0),
    5123: (np.dtype("<u2"), 65535.0),
    5125: (np.dtype("<u4"), None),
    5126: (np.dtype("<f4"), None),
}
TYPE_SHAPES = {"SCALAR": (1, 1), "VEC2": (2, 1), "VEC3": (3, 1), "VEC4": (4, 1), "MAT2": (2, 2),
               "MAT3": (3, 3), "MAT4": (4, 4)}  # (rows, columns)
TOPOLOGIES = {0: "POINTS", 1: "LINES", 2: "LINE_LOOP", 3: "LINE_STRIP", 4: "TRIANGLES", 5: "TRIANGLE_STRIP",
              6: "TRIANGLE_FAN"}
WRAP = {10497: "repeat", 33648: "mirror", 33071: "clamp"}
NEAREST = 9728

# Extensions a file may require that dynlight reads, or may ignore without changing what it bakes.
UNDERSTOOD_EXTENSIONS = {"KHR_texture_transform", "EXT_texture_webp", "KHR_materials_emissive_strength",
                         "KHR_mesh_quantization", "KHR_lights_punctual", "KHR_materials_unlit",
                         "KHR_materials_ior", "KHR_materials_specular", "KHR_materials_clearcoat",
                         "KHR_materials_sheen", "KHR_materials_transmission", "KHR_materials_volume",
                         "KHR_materials_variants", "KHR_materials_iridescence", "KHR_materials_anisotropy",
                         "KHR_materials_dispersion", "KHR_texture_basisu", "EXT_texture_avif",
                         "EXT_mesh_gpu_instancing"}

Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # (x, y, z) -> (x, -z, y)


class GltfError(UserError):
    """Why a glTF file cannot be read (load_gltf prefixes the file's name)."""


class GltfDocument:
    """The JSON of a glTF asset and access to its binary data."""

    def __init__(self, path: Path):
        self.path = Path(path)
        blob = self.path.read_bytes()
        self.files: dict[str, bytes] = {}  # every external file read: name -> bytes (for the identity)
        self.bin_chunk: bytes | None = None
        if blob[:4] == GLB_MAGIC:
            self.json = self._parse_glb(blob)
        else:
            try:
                self.json = json.loads(blob.decode("utf-8-sig"))
            except (UnicodeDecodeError, json.JSONDecodeError) as exc:
                raise GltfError(f"it is neither a GLB nor glTF JSON ({type(exc).__name__}: {exc})") from None
        if not isinstance(self.json, dict):
            raise GltfError("the glTF JSON is not an object")
        version = str(self.json.get("asset", {}).get("version", ""))
        if not version.startswith("2."):
            raise GltfError(f"it is glTF {version or '(no asset.version)'}; dynlight reads glTF 2.0")
        required = set(self.json.get("extensionsRequired", [])) - UNDERSTOOD_EXTENSIONS
        if required:
            raise GltfError(f"it requires glTF extension{'s' if len(required) > 1 else ''} "
                            f"{', '.join(sorted(required))}, which dynlight does not read ({_conversion(required)})")
        self._buffers: dict[int, bytes] = {}
        self._accessors: dict[int, np.ndarray] = {}

    def _parse_glb(self, blob: bytes) -> dict:
        if len(blob) < 20:
            raise GltfError(f"it is a truncated GLB ({len(blob)} bytes)")
        _, version, length = struct.unpack_from("<4sII", blob, 0)
        if version != 2:
            raise GltfError(f"it is a GLB of version {version}; dynlight reads version 2")
        if length > len(blob):
            raise GltfError(f"it is a truncated GLB ({len(blob)} of {length} bytes)")
        offset, doc = 12, None
        while offset + 8 <= length:
            chunk_length, chunk_type = struct.unpack_from("<II", blob, offset)
            data = blob[offset + 8:offset + 8 + chunk_length]
            if len(data) != chunk_length:
                raise GltfError("a GLB chunk runs past the end of the file")
            if chunk_type == CHUNK_JSON and doc is None:
                try:
                    doc = json.loads(data.decode("utf-8"))
                except (UnicodeDecodeError, json.JSONDecodeError) as exc:
                    raise GltfError(f"the GLB's JSON chunk is not valid JSON ({exc})") from None
            elif chunk_type == CHUNK_BIN and self.bin_chunk is None:
                self.bin_chunk = data
            offset += 8 + chunk_length + (-chunk_length % 4)
        if doc is None:
            raise GltfError("the GLB has no JSON chunk")
        return doc

    # --- binary data --------------------------------------------------------------------------
    def _item(self, kind: str, index) -> dict:
        items = self.json.get(kind, [])
        if not isinstance(index, int) or not 0 <= index < len(items):
            raise GltfError(f"{kind}[{index}] does not exist")
        return items[index]

    def read_uri(self, uri: str, what: str) -> bytes:
        """Bytes of a data: URI or of a file relative to the asset (raises FileNotFoundError)."""
        if uri.startswith("data:"):
            header, _, payload = uri.partition(",")
            if header.endswith(";base64"):
                try:
                    return base64.b64decode(payload, validate=False)
                except ValueError as exc:
                    raise GltfError(f"bad base64 data URI in {what} ({exc})") from None
            return unquote_to_bytes(payload)
        path = self.path.parent / unquote(uri)
        data = path.read_bytes()
        self.files[unquote(uri)] = data
        return data

    def buffer(self, index: int) -> bytes:
        if index not in self._buffers:
            b = self._item("buffers", index)
            if "uri" not in b:
                if index != 0 or self.bin_chunk is None:
                    raise GltfError(f"buffers[{index}] has no uri and there is no GLB BIN chunk")
                data = self.bin_chunk
            else:
                try:
                    data = self.read_uri(b["uri"], f"buffers[{index}]")
                except OSError:
                    raise GltfError(f"buffer file {unquote(b['uri'])!r} is missing "
                                    f"(looked in {self.path.parent})") from None
            if len(data) < b.get("byteLength", 0):
                raise GltfError(f"buffers[{index}] holds {len(data)} bytes, fewer than its byteLength "
                                f"{b.get('byteLength')} (truncated)")
            self._buffers[index] = data
        return self._buffers[index]

    def buffer_view(self, index: int) -> tuple[memoryview, int]:
        """(bytes of the view, its byteStride or 0)."""
        v = self._item("bufferViews", index)
        data = self.buffer(v["buffer"])
        start, length = v.get("byteOffset", 0), v["byteLength"]
        if start + length > len(data):
            raise GltfError(f"bufferViews[{index}] runs past the end of its buffer")
        return memoryview(data)[start:start + length], int(v.get("byteStride", 0))

    def _packed(self, view: int, byte_offset: int, count: int, dtype, rows: int, cols: int, stride: int = 0):
        """(count, rows * cols) values from a buffer view, with strides and matrix column padding."""
        data, view_stride = self.buffer_view(view)
        size = dtype.itemsize
        col_bytes = rows * size
        col_stride = -(-col_bytes // 4) * 4 if cols > 1 else col_bytes  # columns start on 4-byte boundaries
        element = col_stride * cols
        stride = stride or view_stride or element
        if count == 0:
            return np.zeros((0, rows * cols), dtype)
        need = byte_offset + stride * (count - 1) + element
        if need > len(data):
            raise GltfError(f"an accessor reads {need} bytes from bufferViews[{view}], which has "
                            f"{len(data)}")
        base = np.frombuffer(data, np.uint8, count=need - byte_offset, offset=byte_offset)
        rows_bytes = np.lib.stride_tricks.as_strided(base, shape=(count, element), strides=(stride, 1))
        raw = np.ascontiguousarray(rows_bytes)
        if col_stride != col_bytes:
            raw = np.ascontiguousarray(raw.reshape(count, cols, col_stride)[:, :, :col_bytes])
        return raw.reshape(count, -1).view(dtype).reshape(count, rows * cols)

    def accessor(self, index: int) -> np.ndarray:
        """The accessor's elements, (count, components): floats as float64 (normalized integers
        converted), plain integers as int64."""
        if index in self._accessors:
            return self._accessors[index]
        a = self._item("accessors", index)
        try:
            dtype, divisor = COMPONENT_TYPES[a["componentType"]]
            rows, cols = TYPE_SHAPES[a["type"]]
            count = int(a["count"])
        except KeyError as exc:
            raise GltfError(f"accessors[{index}] has a bad or missing {exc}") from None
        if "bufferView" in a:
            values = self._packed(a["bufferView"], a.get("byteOffset", 0), count, dtype, rows, cols).copy()
        else:
            values = np.zeros((count, rows * cols), dtype)
        sparse = a.get("sparse")
        if sparse:
            n = int(sparse["count"])
            si, sv = sparse["indices"], sparse["values"]
            idx_dtype = COMPONENT_TYPES[si["componentType"]][0]
            idx = self._packed(si["bufferView"], si.get("byteOffset", 0), n, idx_dtype, 1, 1).reshape(-1)
            idx = idx.astype(np.int64)
            if n and (idx.min() < 0 or idx.max() >= count or (np.diff(idx) <= 0).any()):
                raise GltfError(f"accessors[{index}] has sparse indices out of range or not increasing")
            values[idx] = self._packed(sv["bufferView"], sv.get("byteOffset", 0), n, dtype, rows, cols)
        if dtype.kind == "f":
            out = values.astype(np.float64)
        elif a.get("normalized", False) and divisor is not None:
            out = np.maximum(values.astype(np.float64) / divisor, -1.0)
        else:
            out = values.astype(np.int64)
        self._accessors[index] = out
        return out


# What turns a file that requires an extension into one dynlight reads; the rest are compression
# (Draco, meshopt) or extensions that need a conversion of their own.
CONVERSIONS = {
    "KHR_materials_pbrSpecularGlossiness": "convert its specular-glossiness materials to metallic-roughness "
                                           "first, e.g. gltf-transform metalrough IN OUT",
}
GENERAL_CONVERSION = "decompress or convert the file first, e.g. with gltf-transform"


def _conversion(required: set) -> str:
    """The hint for a file that requires the ``required`` extensions dynlight does not read."""
    hints = sorted({CONVERSIONS[e] for e in required if e in CONVERSIONS})
    if any(e not in CONVERSIONS for e in required):
        hints.append(GENERAL_CONVERSION)
    return "; ".join(hints)


def _local_matrix(node: dict) -> np.ndarray:
    if "matrix" in node:
        return np.asarray(node["matrix"], dtype=np.float64).reshape(4, 4).T  # column-major
    t = np.asarray(node.get("translation", (0, 0, 0)), dtype=np.float64)
    x, y, z, w = np.asarray(node.get("rotation", (0, 0, 0, 1)), dtype=np.float64)
    norm = np.sqrt(x * x + y * y + z * z + w * w) or 1.0
    x, y, z, w = x / norm, y / norm, z / norm, w / norm
    r = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                  [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                  [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
    s = np.asarray(node.get("scale", (1, 1, 1)), dtype=np.float64)
    m = np.eye(4)
    m[:3, :3] = r * s[None, :]
    m[:3, 3] = t
    return m


def triangulate(indices: np.ndarray, mode: int) -> np.ndarray:
    """Vertex indices of a primitive -> (F, 3) triangles, counter-clockwise as the spec orders them."""
    i = np.asarray(indices, dtype=np.int64).reshape(-1)
    if mode == 4:
        return i[:len(i) - len(i) % 3].reshape(-1, 3)
    n = len(i) - 2
    if n <= 0:
        return np.zeros((0, 3), np.int64)
    k = np.arange(n)
    if mode == 5:  # strip: p_k = {v_k, v_(k + 1 + k % 2), v_(k + 2 - k % 2)}
        return np.stack([i[k], i[k + 1 + k % 2], i[k + 2 - k % 2]], axis=1)
    if mode == 6:  # fan: p_k = {v_(k+1), v_(k+2), v_0}
        return np.stack([i[k + 1], i[k + 2], np.full(n, i[0])], axis=1)
    raise ValueError(mode)


class _Loader:
    def __init__(self, doc: GltfDocument, builder: SceneBuilder, up_matrix: np.ndarray):
        self.doc, self.b, self.up = doc, builder, up_matrix
        self.j = doc.json
        self.material_index: dict[int | None, int] = {}
        self.image_index: dict[int, int | None] = {}
        self.image_errors: dict[int, str] = {}
        self.texcoord_sets: set = set()

    # --- materials -----------------------------------------------------------------------------
    def material(self, index: int | None) -> int:
        if index not in self.material_index:
            self.material_index[index] = self.b.add_material(self._material(index))
        return self.material_index[index]

    def _material(self, index: int | None) -> Material:
        if index is None:
            return Material("default")  # the spec's default material: white, opaque
        m = self.doc._item("materials", index)
        name = m.get("name") or f"material{index}"
        pbr = m.get("pbrMetallicRoughness", {})
        factor = tuple(float(c) for c in pbr.get("baseColorFactor", (1.0, 1.0, 1.0, 1.0)))
        strength = float(m.get("extensions", {}).get("KHR_materials_emissive_strength", {}).get("emissiveStrength", 1.0))
        emissive = tuple(float(c) * strength for c in m.get("emissiveFactor", (0.0, 0.0, 0.0)))
        return Material(
            name=name,
            base_color=factor,
            base_color_texture=self.texture(pbr.get("baseColorTexture"), f"material {name!r} base colour"),
            emissive=emissive,
            emissive_texture=self.texture(m.get("emissiveTexture"), f"material {name!r} emission"),
            double_sided=bool(m.get("doubleSided", False)),
            alpha_mode=str(m.get("alphaMode", "OPAQUE")),
        )

    def texture(self, info: dict | None, what: str) -> TextureRef | None:
        if not info:
            return None
        tex = self.doc._item("textures", info["index"])
        ext = tex.get("extensions", {})
        sources = [ext[e]["source"] for e in ("EXT_texture_webp", "EXT_texture_avif") if "source" in ext.get(e, {})]
        if "source" in tex:
            sources.append(tex["source"])
        image = None
        for source in sources:  # the first that decodes: EXT_texture_webp's, then the plain fallback
            image = self.image(source)
            if image is not None:
                break
        if image is None:
            reasons = "; ".join(self.image_errors[i] for i in sources) or "no image"
            self.b.warn(f"{what}: texture {info['index']}: {reasons}; using the colour factor alone")
            return None
        transform = info.get("extensions", {}).get("KHR_texture_transform", {})
        texcoord = int(transform.get("texCoord", info.get("texCoord", 0)))
        if texcoord > 1:
            self.b.warn(f"{what} uses TEXCOORD_{texcoord}; dynlight reads TEXCOORD_0 and _1, so the colour "
                        "factor alone is used")
            return None
        self.texcoord_sets.add(texcoord)
        sampler = self.doc._item("samplers", tex["sampler"]) if "sampler" in tex else {}
        return TextureRef(
            image=image, texcoord=texcoord, transform=_texture_transform(transform),
            wrap=(WRAP.get(sampler.get("wrapS", 10497), "repeat"), WRAP.get(sampler.get("wrapT", 10497), "repeat")),
            nearest=sampler.get("magFilter") == NEAREST,
        )

    def image(self, index: int) -> int | None:
        """The scene image of images[index], decoded once; None (the reason in image_errors) if it
        is missing or cannot be decoded."""
        if index in self.image_index:
            return self.image_index[index]
        from PIL import Image

        img = self.doc._item("images", index)
        label = img.get("uri", "")[:60] if not img.get("uri", "").startswith("data:") else f"images[{index}]"
        result = None
        try:
            if "bufferView" in img:
                data = bytes(self.doc.buffer_view(img["bufferView"])[0])
            elif "uri" in img:
                data = self.doc.read_uri(img["uri"], f"images[{index}]")
            else:
                raise ValueError("no uri or bufferView")
            with Image.open(io.BytesIO(data)) as pil:
                pixels = np.asarray(pil.convert("RGBA"), dtype=np.uint8)
            name = img.get("name") or (Path(unquote(img["uri"])).name if "uri" in img and not
                                       img["uri"].startswith("data:") else f"image{index}")
            result = self.b.add_image(SceneImage(name, pixels, hashlib.sha256(data).hexdigest()))
        except FileNotFoundError:
            self.image_errors[index] = f"image {label!r} is missing"
        except Exception as exc:  # noqa: BLE001 - an unreadable image only loses its texture
            reason = first_line(exc)
            self.image_errors[index] = f"image {label!r} cannot be read ({reason})"
        self.image_index[index] = result
        return result

    # --- geometry ------------------------------------------------------------------------------
    def run(self) -> None:
        j = self.j
        nodes = j.get("nodes", [])
        scenes = j.get("scenes", [])
        if scenes:
            scene_index = j.get("scene", 0)
            roots = list(self.doc._item("scenes", scene_index).get("nodes", []))
        else:  # no scenes: every node that is nobody's child
            children = {c for n in nodes for c in n.get("children", [])}
            roots = [i for i in range(len(nodes)) if i not in children]
        world: dict[int, np.ndarray] = {}
        scale_of: dict[int, float | None] = {}
        stack = [(r, np.eye(4), None) for r in reversed(roots)]
        order = []
        while stack:
            index, parent, inherited_scale = stack.pop()
            node = self.doc._item("nodes", index)
            if index in world:
                raise GltfError(f"node {index} appears twice in the node hierarchy (a cycle or "
                                "a shared child, which glTF forbids)")
            world[index] = parent @ _local_matrix(node)
            scale_of[index] = _lightmap_scale(node, index, inherited_scale)
            order.append(index)
            for child in reversed(node.get("children", [])):
                stack.append((child, world[index], scale_of[index]))
        for index in order:
            node = nodes[index]
            if "mesh" in node:
                self.instance(index, node, world[index], scale_of[index], world)

    def instance(self, node_index: int, node: dict, matrix: np.ndarray, lightmap_scale, world) -> None:
        mesh_index = node["mesh"]
        mesh = self.doc._item("meshes", mesh_index)
        name = node.get("name") or f"node{node_index}"
        mesh_name = mesh.get("name") or f"mesh{mesh_index}"
        weights = node.get("weights", mesh.get("weights"))
        skin = self.doc._item("skins", node["skin"]) if "skin" in node else None
        gpu = node.get("extensions", {}).get("EXT_mesh_gpu_instancing")
        if gpu is None:
            placements = [(name, matrix)]
        else:  # every instance is geometry of its own, with its own lightmap block
            placements = [(f"{name}#{k}", matrix @ m)
                          for k, m in enumerate(self.gpu_instances(gpu, f"node {name!r}"))]
        for object_name, placed in placements:
            obj = self.b.add_object(ObjectInfo(name=object_name, mesh=mesh_name, lightmap_scale=lightmap_scale))
            for prim in mesh.get("primitives", []):
                self.primitive(obj, prim, placed, weights, skin, world, f"mesh {mesh.get('name') or mesh_index!r}")

    def gpu_instances(self, ext: dict, label: str) -> np.ndarray:
        """EXT_mesh_gpu_instancing: (N, 4, 4) float64 instance matrices T x R x S from the
        TRANSLATION (VEC3), ROTATION (VEC4 unit quaternion x, y, z, w; float or normalized
        integers) and SCALE (VEC3) accessors, each absent one the identity. An instance's world
        transform is the node's world transform times its own."""
        attributes = ext.get("attributes", {}) if isinstance(ext, dict) else {}
        widths = {"TRANSLATION": 3, "ROTATION": 4, "SCALE": 3}
        arrays = {}
        for key, width in widths.items():
            if key in attributes:
                a = self.doc.accessor(attributes[key])
                if a.shape[1] != width:
                    raise GltfError(f"{label}: EXT_mesh_gpu_instancing {key} must be a VEC{width} accessor "
                                    f"(accessors[{attributes[key]}] has {a.shape[1]} components)")
                if not np.isfinite(a).all():
                    raise GltfError(f"{label}: EXT_mesh_gpu_instancing {key} has non-finite values")
                arrays[key] = a.astype(np.float64)
        if not arrays:
            raise GltfError(f"{label}: EXT_mesh_gpu_instancing has no TRANSLATION, ROTATION or SCALE attribute")
        counts = {len(a) for a in arrays.values()}
        if len(counts) != 1:
            raise GltfError(f"{label}: the EXT_mesh_gpu_instancing attributes have different counts "
                            f"({', '.join(f'{k} {len(a):,}' for k, a in arrays.items())})")
        n = counts.pop()
        t = arrays.get("TRANSLATION", np.zeros((n, 3)))
        q = arrays.get("ROTATION", np.tile([0.0, 0.0, 0.0, 1.0], (n, 1)))
        s = arrays.get("SCALE", np.ones((n, 3)))
        norm = np.linalg.norm(q, axis=1, keepdims=True)
        x, y, z, w = (q / np.where(norm > 0, norm, 1.0)).T
        r = np.stack([np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
                      np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
                      np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], 1)
        m = np.tile(np.eye(4), (n, 1, 1))
        m[:, :3, :3] = r * s[:, None, :]
        m[:, :3, 3] = t
        return m

    def primitive(self, obj, prim, matrix, weights, skin, world, label) -> None:
        attrs = prim.get("attributes", {})
        mode = int(prim.get("mode", 4))
        if mode not in (4, 5, 6):
            topology = TOPOLOGIES.get(mode, f"mode-{mode}")
            self.b.report.skipped_primitives[topology] = self.b.report.skipped_primitives.get(topology, 0) + 1
            return
        if "POSITION" not in attrs:
            self.b.report.skipped_primitives["no-POSITION"] = self.b.report.skipped_primitives.get("no-POSITION", 0) + 1
            return
        acc = self.doc.accessor
        positions = acc(attrs["POSITION"])[:, :3].astype(np.float64)
        if not np.isfinite(positions).all():
            bad = int((~np.isfinite(positions).all(axis=1)).sum())
            raise GltfError(f"{label} has {bad:,} non-finite vertex positions "
                            f"(accessors[{attrs['POSITION']}])")
        normals = acc(attrs["NORMAL"])[:, :3].astype(np.float64) if "NORMAL" in attrs else None
        for key, index in attrs.items():  # every attribute has one element per vertex (3.7.2.1)
            if key in ("POSITION", "NORMAL", "TEXCOORD_0", "TEXCOORD_1", "COLOR_0") or key.startswith(("JOINTS_", "WEIGHTS_")):
                if self.doc.accessor(index).shape[0] != len(positions):
                    raise GltfError(f"{label}: attribute {key} has {self.doc.accessor(index).shape[0]:,} elements, "
                                    f"POSITION {len(positions):,}")
        targets = prim.get("targets", [])
        if targets and weights:
            for w, target in zip(weights, targets):
                if w and "POSITION" in target:
                    positions += w * acc(target["POSITION"])[:, :3]
                if w and normals is not None and "NORMAL" in target:
                    normals += w * acc(target["NORMAL"])[:, :3]
        n = len(positions)
        indices = acc(prim["indices"]).reshape(-1) if "indices" in prim else np.arange(n)
        if len(indices) and (indices.min() < 0 or indices.max() >= n):
            raise GltfError(f"{label} has indices past its {n:,} vertices")
        faces = triangulate(indices, mode)

        def attr(key, width):
            return acc(attrs[key])[:, :width] if key in attrs else None

        uv0, uv1 = attr("TEXCOORD_0", 2), attr("TEXCOORD_1", 2)
        colour = attr("COLOR_0", 4)
        flip = None
        if skin is not None and "JOINTS_0" in attrs and "WEIGHTS_0" in attrs:
            positions, normals, flip = self.skinned(skin, attrs, positions, normals, world, matrix)
            faces = np.where(flip[faces[:, 0]][:, None], faces[:, [0, 2, 1]], faces)
            matrix = np.eye(4)
        m3 = matrix[:3, :3]
        positions = positions @ m3.T + matrix[:3, 3]
        if normals is not None:
            try:
                normal_matrix = np.linalg.inv(m3).T
            except np.linalg.LinAlgError:
                normal_matrix = None  # a singular transform flattens the mesh; cleaning drops it
            normals = normals @ normal_matrix.T if normal_matrix is not None else None
        if np.linalg.det(m3) < 0:
            faces = faces[:, [0, 2, 1]]
        positions = positions @ self.up.T
        if normals is not None:
            normals = normals @ self.up.T
        self.b.add_triangles(obj, self.material(prim.get("material")), positions, faces, normals, uv0, uv1, colour)

    def skinned(self, skin, attrs, positions, normals, world, node_matrix):
        """Bind-pose skinning (3.7.3): the node's own transform is replaced by the joints' (a vertex
        whose weights are all zero, which exporters do write, keeps the node's). Returns world
        positions, normals and, per vertex, whether its transform mirrors (the winding flips)."""
        acc = self.doc.accessor
        joints = skin.get("joints", [])
        inverse_bind = (acc(skin["inverseBindMatrices"]).reshape(-1, 4, 4).transpose(0, 2, 1)
                        if "inverseBindMatrices" in skin else np.tile(np.eye(4), (len(joints), 1, 1)))
        joint_matrix = np.stack([world.get(jn, np.eye(4)) @ inverse_bind[k] for k, jn in enumerate(joints)])
        blend = np.zeros((len(positions), 4, 4))
        for set_index in range(4):
            jk, wk = f"JOINTS_{set_index}", f"WEIGHTS_{set_index}"
            if jk not in attrs or wk not in attrs:
                break
            j_ids = np.clip(acc(attrs[jk]).astype(np.int64), 0, len(joints) - 1)
            wts = acc(attrs[wk])
            for c in range(4):
                blend += wts[:, c, None, None] * joint_matrix[j_ids[:, c]]
        unweighted = np.abs(blend[:, :3, :3]).sum(axis=(1, 2)) < 1e-12
        blend[unweighted] = node_matrix
        p = np.einsum("vij,vj->vi", blend[:, :3, :3], positions) + blend[:, :3, 3]
        det = np.linalg.det(blend[:, :3, :3])
        if normals is not None:
            regular = np.abs(det) > 1e-30
            inverse = np.zeros_like(blend[:, :3, :3])
            inverse[regular] = np.linalg.inv(blend[regular, :3, :3])
            normals = np.einsum("vij,vj->vi", inverse.transpose(0, 2, 1), normals)  # zero where singular: recomputed
        return p, normals, det < 0


def _texture_transform(ext: dict) -> tuple:
    """KHR_texture_transform as a row-major 3x3 matrix: translation x rotation x scale."""
    ox, oy = ext.get("offset", (0.0, 0.0))
    r = float(ext.get("rotation", 0.0))
    sx, sy = ext.get("scale", (1.0, 1.0))
    c, s = np.cos(r), np.sin(r)
    t = np.array([[1, 0, ox], [0, 1, oy], [0, 0, 1]], dtype=np.float64)
    # uv' = (c u + s v, -s u + c v): the UVs turn counter-clockwise as seen on the image (v down),
    # the image clockwise. This is what the extension's example means ("offset [0, 1], rotation
    # pi/2, scale 0.5 uses the lower left quadrant, rotated clockwise 90 degrees") and what
    # three.js and the Khronos TextureTransformTest expect; the README's GLSL, read as
    # column-major, would turn the other way.
    rot = np.array([[c, s, 0], [-s, c, 0], [0, 0, 1]], dtype=np.float64)
    sc = np.diag([sx, sy, 1.0])
    m = t @ rot @ sc
    return tuple(tuple(float(v) for v in row) for row in m)


def _lightmap_scale(node: dict, index: int, inherited):
    extras = node.get("extras")
    if not isinstance(extras, dict) or "lightmap_scale" not in extras:
        return inherited
    value = extras["lightmap_scale"]
    lo, hi = LIGHTMAP_SCALE_RANGE
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not (lo <= float(value) <= hi):
        raise GltfError(f"node {node.get('name') or index!r} has extras.lightmap_scale = {value!r}; "
                        f"it must be a number in [{lo:g}, {hi:g}]")
    return float(value)


def load_gltf(path: Path, up: str = "y") -> SceneBuilder:
    """Read a glTF 2.0 file into a SceneBuilder (``up``: the file's up axis, "y" per the spec)."""
    try:
        return _load(path, up)
    except GltfError as exc:
        raise UserError(f"cannot read scene file {path}: {exc}") from None
    except (KeyError, TypeError, ValueError, IndexError, AttributeError, OverflowError) as exc:
        # a structure the spec does not allow (a missing required property, a wrong type, an
        # array of the wrong length): malformed, whatever the detail
        detail = f"{type(exc).__name__}: {exc}" if str(exc) else type(exc).__name__
        raise UserError(f"cannot read scene file {path}: malformed glTF ({detail})") from None


def _load(path: Path, up: str) -> SceneBuilder:
    doc = GltfDocument(path)
    builder = SceneBuilder(Path(path).stem, f"file:{Path(path).resolve()}", up=up, options={"format": "gltf", "up": up},
                           missing_normals="flat")
    loader = _Loader(doc, builder, Y_UP_TO_Z_UP if up == "y" else np.eye(3))
    loader.run()
    # the identity covers the bytes of every external file too (through the arrays they decode to,
    # and, for images, through their digests); record their names for the report
    builder.options["files"] = sorted(doc.files)
    return builder


# the registration: viewer/scene/__init__.py gathers every loader module's SCENE_FORMATS
SCENE_FORMATS = (SceneFormat("gltf", "glTF 2.0", (".gltf", ".glb"), up="y", load=load_gltf, up_note="as its spec says"),)


# --- writing ----------------------------------------------------------------------------------------

def write_glb(objects, generator: str) -> bytes:
    """A +Y-up GLB of plain meshes: one node, mesh and material per object.

    ``objects``: iterable of (name, positions (V, 3) z-up metres, faces (F, 3), normals (V, 3), albedo (3,)).
    Positions and normals are converted to glTF's +Y up: dynlight (x, y, z) -> glTF (x, z, -y).
    """
    z_to_y = Y_UP_TO_Z_UP.T  # the inverse rotation
    binary = bytearray()
    views, accessors, meshes, nodes, materials = [], [], [], [], []

    def add(array: np.ndarray, kind: str, component: int, target: int, minmax: bool = False) -> int:
        while len(binary) % 4:
            binary.append(0)
        data = np.ascontiguousarray(array).tobytes()
        views.append({"buffer": 0, "byteOffset": len(binary), "byteLength": len(data), "target": target})
        binary.extend(data)
        acc = {"bufferView": len(views) - 1, "componentType": component, "count": int(len(array)), "type": kind}
        if minmax:
            acc["min"] = [float(v) for v in array.min(axis=0)]
            acc["max"] = [float(v) for v in array.max(axis=0)]
        accessors.append(acc)
        return len(accessors) - 1

    for name, positions, faces, normals, albedo in objects:
        p = (np.asarray(positions, np.float64) @ z_to_y.T).astype("<f4")
        n = (np.asarray(normals, np.float64) @ z_to_y.T).astype("<f4")
        pos_acc = add(p, "VEC3", 5126, 34962, minmax=True)
        nrm_acc = add(n, "VEC3", 5126, 34962)
        idx_acc = add(np.asarray(faces).astype("<u4").reshape(-1), "SCALAR", 5125, 34963)
        materials.append({"name": name, "pbrMetallicRoughness": {
            "baseColorFactor": [float(c) for c in albedo] + [1.0], "metallicFactor": 0.0, "roughnessFactor": 1.0}})
        meshes.append({"name": name, "primitives": [{"attributes": {"POSITION": pos_acc, "NORMAL": nrm_acc},
                                                      "indices": idx_acc, "material": len(materials) - 1}]})
        nodes.append({"name": name, "mesh": len(meshes) - 1})
    while len(binary) % 4:
        binary.append(0)
    doc = {"asset": {"version": "2.0", "generator": generator}, "scene": 0,
           "scenes": [{"nodes": list(range(len(nodes)))}], "nodes": nodes, "meshes": meshes,
           "materials": materials, "accessors": accessors, "bufferViews": views,
           "buffers": [{"byteLength": len(binary)}]}
    text = json.dumps(doc, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 4)
    total = 12 + 8 + len(text) + 8 + len(binary)
    return (struct.pack("<4sII", GLB_MAGIC, 2, total) + struct.pack("<II", len(text), CHUNK_JSON) + text
            + struct.pack("<II", len(binary), CHUNK_BIN) + bytes(binary))
