"""Shared GL helpers: programs from ``shaders/``, the scene mesh, texture uploads, pass timing.

Programs follow moderngl-window's single-file convention: one ``.glsl`` file per program with
``#if defined VERTEX_SHADER`` / ``FRAGMENT_SHADER`` sections, ``#include "name.glsl"`` lines
resolved from ``shaders/include/``, and compile-time sizes passed as ``defines``. A renderer
owns a ProgramCache of its programs by (name, defines), as pyrender's ShaderProgramCache does, and
releases them with it: nothing here holds a context or its objects in a module global.
"""

from __future__ import annotations

import re
import time
from contextlib import contextmanager

import moderngl
import numpy as np

from viewer.errors import UserError
from viewer.resources import shader_dir

GL_VERSION_REQUIRED = 330  # OpenGL 3.3 core
_INCLUDE = re.compile(r'^\s*#include\s+"([^"]+)"\s*$', re.MULTILINE)


def check_context(ctx) -> None:
    """One-line error naming what is missing if the context cannot run dynlight."""
    if ctx.version_code < GL_VERSION_REQUIRED:
        raise UserError(f"OpenGL {GL_VERSION_REQUIRED // 100}.{GL_VERSION_REQUIRED % 100 // 10} core is required; "
                        f"this context is {ctx.version_code // 100}.{ctx.version_code % 100 // 10} "
                        f"({ctx.info.get('GL_RENDERER', '?')})")


def gl_limit(ctx, name: str, fallback: int) -> int:
    """An integer limit of ``ctx.info`` (GL_MAX_...), ``fallback`` where the driver does not say."""
    value = ctx.info.get(name)
    return int(value) if isinstance(value, (int, float)) else fallback


def check_limits(ctx, samples: int, keep: int, lightmap_size: tuple[int, int]) -> None:
    """One-line UserError, before anything is uploaded, if this GL cannot hold the view's data:
    the N baked samples and the K coefficient layers as texture array layers
    (GL_MAX_ARRAY_TEXTURE_LAYERS, at least 256 in GL 3.3) and the atlas as a texture
    (GL_MAX_TEXTURE_SIZE, at least 1024), and K per-layer vec4 in a uniform block
    (GL_MAX_UNIFORM_BLOCK_SIZE, at least 16 KiB: K <= 1024; 64 KiB on most GPUs and llvmpipe:
    K <= 4096). Per-layer values travel in uniform blocks (layer_block), not in default-block
    uniform arrays, so GL_MAX_FRAGMENT_UNIFORM_COMPONENTS does not limit K."""
    renderer = ctx.info.get("GL_RENDERER", "this OpenGL")
    layers = gl_limit(ctx, "GL_MAX_ARRAY_TEXTURE_LAYERS", 256)
    if samples > layers:
        raise UserError(f"the bake has {samples} samples but {renderer} allows at most {layers} texture array "
                        f"layers (GL_MAX_ARRAY_TEXTURE_LAYERS): bake with --samples {layers} or fewer")
    if keep > layers:
        raise UserError(f"K = {keep} coefficient layers but {renderer} allows at most {layers} texture array "
                        f"layers (GL_MAX_ARRAY_TEXTURE_LAYERS): use --coeffs {layers} or fewer")
    size = gl_limit(ctx, "GL_MAX_TEXTURE_SIZE", 1024)
    w, h = lightmap_size
    if max(w, h) > size:
        raise UserError(f"the bake's atlas is {w}x{h} texels but {renderer} allows textures up to {size}x{size} "
                        f"(GL_MAX_TEXTURE_SIZE): bake with --resolution {size} or less")
    block = gl_limit(ctx, "GL_MAX_UNIFORM_BLOCK_SIZE", 16384)
    if keep * STD140_VEC4 > block:
        most = block // STD140_VEC4
        raise UserError(f"K = {keep} per-layer values need {keep * STD140_VEC4} bytes of uniform block but {renderer} "
                        f"allows {block} (GL_MAX_UNIFORM_BLOCK_SIZE): use --coeffs {most} or fewer")


def _resolve_includes(source: str, seen: tuple = (), done: set | None = None) -> str:
    """``source`` with its ``#include`` lines replaced by the files (shaders/include/), each file
    once per program (a later include of one already in is dropped, like ``#pragma once``)."""
    done = set() if done is None else done

    def replace(match):
        name = match.group(1)
        if name in seen:
            raise RuntimeError(f"circular #include of {name}")
        if name in done:
            return ""
        done.add(name)
        path = shader_dir() / "include" / name
        return _resolve_includes(path.read_text(), seen + (name,), done)

    return _INCLUDE.sub(replace, source)


def shader_source(name: str, stage: str, defines: dict | None = None) -> str:
    """Source of one stage ("VERTEX_SHADER", "FRAGMENT_SHADER") of ``shaders/<name>.glsl``."""
    text = (shader_dir() / f"{name}.glsl").read_text()
    version, _, body = text.partition("\n")
    if not version.startswith("#version"):
        raise RuntimeError(f"shaders/{name}.glsl must start with a #version line")
    lines = [version, f"#define {stage} 1"]
    for key, value in sorted((defines or {}).items()):
        lines.append(f"#define {key} {value}")
    return "\n".join(lines) + "\n#line 2\n" + _resolve_includes(body)


def load_program(ctx, name: str, defines: dict | None = None):
    """A new moderngl Program from ``shaders/<name>.glsl`` with ``defines``; the caller owns it
    (releases it, or gets it from a ProgramCache that does)."""
    return ctx.program(vertex_shader=shader_source(name, "VERTEX_SHADER", defines),
                       fragment_shader=shader_source(name, "FRAGMENT_SHADER", defines))


class ProgramCache:
    """The programs of one owner (a Renderer) in one context, by (name, defines), each compiled
    once; ``clear()`` releases them all (pyrender's ShaderProgramCache is the model)."""

    def __init__(self, ctx):
        self.ctx = ctx
        self._programs: dict[tuple, object] = {}

    def get(self, name: str, defines: dict | None = None):
        key = (name, tuple(sorted((defines or {}).items())))
        if key not in self._programs:
            self._programs[key] = load_program(self.ctx, name, defines)
        return self._programs[key]

    def __len__(self) -> int:
        return len(self._programs)

    def clear(self) -> None:
        for prog in self._programs.values():
            prog.release()
        self._programs.clear()


def set_uniform(prog, name: str, value) -> None:
    """Set a uniform if the compiled program kept it (drivers drop unused ones)."""
    if name in prog:
        member = prog[name]
        if isinstance(value, np.ndarray):
            member.write(np.ascontiguousarray(value, dtype="f4").tobytes())
        else:
            member.value = value


class _Uniforms:
    """One uniform of several programs (the variants of a SceneProgram), set on all at once."""

    def __init__(self, members):
        self._members = members

    def write(self, data) -> None:
        for m in self._members:
            m.write(data)

    @property
    def value(self):
        return self._members[0].value

    @value.setter
    def value(self, v) -> None:
        for m in self._members:
            m.value = v


class SceneProgram:
    """A scene program in the variants the mesh's draws need: plain (albedo per vertex) and, where
    the scene has base-colour textures, textured (``#define ALBEDO_TEXTURE``). Uniforms set on it
    reach every variant (``set_uniform`` and ``prog[name].write`` work as on a Program)."""

    def __init__(self, programs: ProgramCache, name: str, defines: dict | None = None, textured: bool = False):
        defines = dict(defines or {})
        self.variants = {False: programs.get(name, defines)}
        if textured:
            self.variants[True] = programs.get(name, {**defines, "ALBEDO_TEXTURE": 1})

    def variant(self, textured: bool):
        return self.variants[textured]

    def __contains__(self, name: str) -> bool:
        return any(name in p for p in self.variants.values())

    def __getitem__(self, name: str) -> _Uniforms:
        members = [p[name] for p in self.variants.values() if name in p]
        if not members:
            raise KeyError(name)
        return _Uniforms(members)


GL_SRGB8_ALPHA8 = 0x8C43
SORT_BUCKETS = 16  # slices of the view depth the triangles are ordered by (SceneMesh.sort_for_view)
ALBEDO_UNIT = 7  # texture unit of the albedo maps (modes use 0..2)


def albedo_texture(ctx, pixels: np.ndarray, wrap: tuple, nearest: bool):
    """An sRGB, mipmapped texture of an (H, W, 4) uint8 image with glTF wrap modes.

    moderngl offers repeat and clamp-to-edge; a mirrored axis is uploaded mirrored once (twice the
    size along it) and repeated, with the UVs halved along it (SceneMesh), which is the same.
    """
    from PIL import Image

    img = pixels
    if wrap[0] == "mirror":
        img = np.concatenate([img, img[:, ::-1]], axis=1)
    if wrap[1] == "mirror":
        img = np.concatenate([img, img[::-1]], axis=0)
    limit = int(ctx.info.get("GL_MAX_TEXTURE_SIZE", 4096))
    h, w = img.shape[:2]
    if max(h, w) > limit:  # a texture larger than this GL allows: downscale, keeping the aspect
        scale = limit / max(h, w)
        img = np.asarray(Image.fromarray(img).resize((max(1, int(w * scale)), max(1, int(h * scale))),
                                                     Image.Resampling.BOX))
        h, w = img.shape[:2]
    tex = ctx.texture((w, h), 4, np.ascontiguousarray(img, dtype=np.uint8).tobytes(), internal_format=GL_SRGB8_ALPHA8)
    tex.build_mipmaps()
    tex.filter = (ctx.LINEAR_MIPMAP_LINEAR, ctx.NEAREST if nearest else ctx.LINEAR)
    tex.repeat_x = wrap[0] != "clamp"
    tex.repeat_y = wrap[1] != "clamp"
    return tex


class SceneMesh:
    """The scene as one indexed, interleaved vertex buffer: position, normal, lightmap UV, albedo,
    base-colour UV; faces sorted by albedo texture, one draw per texture.

    Corners with the same attributes are merged, so a vertex shared by several triangles runs
    the vertex shader once (it matters on software rasterizers, where vertex work is CPU work);
    corners that differ in any attribute (a cube's edges) stay apart, so per-face data is exact.
    Untextured faces are drawn in one call with the plain program variant; each base-colour
    texture (image, wrap modes, filter) gets its own call with the textured one (SceneProgram).
    """

    FORMAT = "3f 3f 2f 3f 2f"
    ATTRIBUTES = ("in_position", "in_normal", "in_lightmap_uv", "in_albedo", "in_base_uv")

    def __init__(self, ctx, scene, uv: np.ndarray):
        if uv.shape != (len(scene.faces), 3, 2):
            raise UserError(f"the bake's UVs are for {uv.shape[0]} triangles but scene {scene.name!r} has "
                            f"{len(scene.faces)}: bake it again")
        # one texture per (image, wrap, filter); -1 for untextured materials
        keys, material_group = [], []
        for m in scene.materials:
            ref = m.base_color_texture
            key = None if ref is None else (ref.image, ref.wrap, ref.nearest)
            if key is not None and key not in keys:
                keys.append(key)
            material_group.append(-1 if key is None else keys.index(key))
        face_group = np.asarray(material_group, dtype=np.int64)[scene.face_material]
        order = np.argsort(face_group, kind="stable")
        faces = scene.faces[order]
        base_uv = scene.base_color_uv().astype(np.float64)
        for g, (_, wrap, _) in enumerate(keys):  # mirrored axes: the texture is twice as long (albedo_texture)
            halve = np.array([0.5 if w == "mirror" else 1.0 for w in wrap])
            if (halve != 1.0).any():
                vertices = np.unique(scene.faces[face_group == g])
                base_uv[vertices] *= halve
        positions = scene.positions[faces].reshape(-1, 3)
        normals = scene.normals[faces].reshape(-1, 3)
        albedo = scene.vertex_albedo()[faces].reshape(-1, 3)
        corners = np.ascontiguousarray(np.hstack([positions, normals, uv[order].reshape(-1, 2), albedo,
                                                  base_uv[faces].reshape(-1, 2)]).astype("f4"))
        records = corners.view(np.dtype((np.void, corners.dtype.itemsize * corners.shape[1]))).ravel()
        _, first, inverse = np.unique(records, return_index=True, return_inverse=True)
        self.vertex_count = len(first)
        self.index_count = len(corners)
        self.buffer = ctx.buffer(corners[first].tobytes())
        self._file_triangles = inverse.astype("u4").reshape(-1, 3)  # in file order (within each draw)
        self.index_buffer = ctx.buffer(self._file_triangles.tobytes())
        self._file_corners = positions.reshape(-1, 3, 3).astype(np.float32)  # their corners' positions
        self._sorted_for = None
        self.ctx = ctx
        self._vaos: dict[int, object] = {}
        self.textures = [albedo_texture(ctx, scene.images[image].pixels, wrap, nearest) for image, wrap, nearest in keys]
        sorted_groups = face_group[order]
        self.draws = []  # (texture or None, first index, index count)
        for g in np.unique(sorted_groups):
            rows = np.flatnonzero(sorted_groups == g)
            self.draws.append((None if g < 0 else self.textures[g], int(rows[0]) * 3, len(rows) * 3))
        self.textured = bool(self.textures)

    def sort_for_view(self, view_proj: np.ndarray) -> bool:
        """Order each draw's triangles front to back for a perspective view, coarsely: by which of
        SORT_BUCKETS slices of the view depth their nearest corner falls in, keeping the file's
        order within a slice (which keeps the vertices a GPU has just shaded close together). The
        depth test then rejects hidden fragments before they are shaded: a level seen from above
        has 2.3 layers of surfaces per pixel. Measured on zdm2 at 1920x1080 (llvmpipe), lerp: 79 ms
        a frame in file order, 62 ms with 16 slices, 64 ms sorted triangle by triangle (which costs
        thesis-room subdivided to 1e6 triangles a fifth of its frame; 16 slices cost it nothing
        measurable). Sorted again only when the view has turned by more than a hundredth of a
        radian (moving the eye does not change the order). Returns whether it sorted."""
        depth_row = np.asarray(view_proj, dtype=np.float64)[3]  # clip w = view depth (perspective)
        if not np.abs(depth_row[:3]).any():
            return False  # orthographic: no depth in w
        direction = depth_row[:3] / np.linalg.norm(depth_row[:3])
        # the order by view depth, forward . (p - eye), depends on the direction only, not on the eye
        if self._sorted_for is not None and np.abs(direction - self._sorted_for).max() < 0.01:
            return False
        self._sorted_for = direction
        depth = (self._file_corners @ direction.astype(np.float32)).min(axis=1)
        lo, hi = float(depth.min()), float(depth.max())
        key = np.minimum(((depth - lo) * (SORT_BUCKETS / max(hi - lo, 1e-30))).astype(np.int64), SORT_BUCKETS - 1)
        order = np.empty(len(depth), dtype=np.int64)
        for _, first, count in self.draws:
            a, b = first // 3, (first + count) // 3
            order[a:b] = a + np.argsort(key[a:b], kind="stable")
        self.index_buffer.write(np.ascontiguousarray(self._file_triangles[order]).tobytes())
        return True

    def vao(self, prog):
        """A vertex array for ``prog`` (attributes it does not use are skipped)."""
        if prog.glo not in self._vaos:
            names = [a if a in prog else None for a in self.ATTRIBUTES]
            # unused attributes become padding bytes ("3f" -> "12x")
            fmt = " ".join(part if name else f"{int(part[0]) * 4}x" for part, name in zip(self.FORMAT.split(), names))
            self._vaos[prog.glo] = self.ctx.vertex_array(prog, [(self.buffer, fmt, *[n for n in names if n])],
                                                         index_buffer=self.index_buffer, index_element_size=4)
        return self._vaos[prog.glo]

    def render(self, prog):
        """Draw the scene with ``prog``: a SceneProgram (one draw per albedo texture) or a plain
        Program (one draw of every triangle, as the shadow map's depth pass)."""
        if not isinstance(prog, SceneProgram):
            self.vao(prog).render()
            return
        for texture, first, count in self.draws:
            p = prog.variant(texture is not None)
            if texture is not None:
                texture.use(ALBEDO_UNIT)
                p["u_albedo_map"].value = ALBEDO_UNIT
            self.vao(p).render(vertices=count, first=first)

    def release(self):
        for vao in self._vaos.values():
            vao.release()
        self._vaos.clear()
        for tex in self.textures:
            tex.release()
        self.buffer.release()
        self.index_buffer.release()


def texture_array_rgb(ctx, layers: np.ndarray, dtype: str = "f1", filtered: bool = True):
    """(L, H, W, 3) array -> a sampler2DArray texture (row 0 = v = 0). dtype 'f1' uint8 or 'f2'."""
    n, h, w, c = layers.shape
    np_dtype = {"f1": np.uint8, "f2": np.float16, "f4": np.float32}[dtype]
    # the array itself (buffer protocol), not a bytes copy: a 400 MB upload needs no second 400 MB
    tex = ctx.texture_array((w, h, n), c, np.ascontiguousarray(layers, dtype=np_dtype), dtype=dtype, alignment=1)
    tex.filter = (ctx.LINEAR, ctx.LINEAR) if filtered else (ctx.NEAREST, ctx.NEAREST)
    tex.repeat_x = tex.repeat_y = False
    return tex


STD140_VEC4 = 16  # bytes per element of a std140 array of vec3 or vec4


def layer_block(ctx, values: np.ndarray, buf=None):
    """(K, 3) per-layer values -> a uniform buffer for a std140 block ``vec4 name[K]`` (each vec3
    padded to 16 bytes); ``buf``: one of the same K to overwrite. A uniform block instead of a
    default-block uniform array, whose K vec3 overflow the GL's uniform components (1024
    guaranteed) long before K reaches N; a block may hold GL_MAX_UNIFORM_BLOCK_SIZE bytes
    (check_limits) and is read as fast as plain uniforms (a texture table cost llvmpipe up to
    twice the expansion time)."""
    values = np.asarray(values, dtype=np.float32).reshape(-1, 3)
    padded = np.zeros((len(values), 4), np.float32)
    padded[:, :3] = values
    if buf is None:
        return ctx.buffer(padded)
    buf.write(padded)
    return buf


def texture_2d(ctx, image: np.ndarray, dtype: str = "f1", filtered: bool = True):
    """(H, W, C) array -> a 2D texture (row 0 = v = 0)."""
    h, w = image.shape[:2]
    c = 1 if image.ndim == 2 else image.shape[2]
    np_dtype = {"f1": np.uint8, "f2": np.float16, "f4": np.float32}[dtype]
    tex = ctx.texture((w, h), c, np.ascontiguousarray(image, dtype=np_dtype), dtype=dtype, alignment=1)
    tex.filter = (ctx.LINEAR, ctx.LINEAR) if filtered else (ctx.NEAREST, ctx.NEAREST)
    tex.repeat_x = tex.repeat_y = False
    return tex


PASS_NAMES = ("upload", "shadow", "expand", "scene", "hud")  # columns of frame logs and reports


class PassTimes:
    """Milliseconds per pass for one frame: GPU timer queries and wall clock around ctx.finish().

    ``wall_ms`` holds the passes timed with the wall clock (none on frames timed without
    per-pass drains, see PassTimer.wall_passes). ``gpu_ms`` reads the frame's timer queries on
    first access, which waits for the GPU: read it after the frame, not between its passes.
    """

    def __init__(self, gpu_ms: dict | None = None, wall_ms: dict | None = None):
        self.wall_ms = dict(wall_ms or {})
        self._gpu_ms = dict(gpu_ms or {})
        self._pending: list = []  # (pass name, query) not read yet

    @property
    def gpu_ms(self) -> dict:
        for name, query in self._pending:
            self._gpu_ms[name] = self._gpu_ms.get(name, 0.0) + query.elapsed / 1e6
        self._pending.clear()
        return self._gpu_ms


class PassTimer:
    """Times passes with a GPU timer query *and*, when ``wall_passes``, a wall clock around
    ``ctx.finish()``.

    Timer queries are right on real GPUs and meaningless on software rasterizers such as
    llvmpipe (a few ms whatever the work); the wall clock, with the pipeline drained before and
    after each pass, is meaningful everywhere. Reports say which clock a number comes from.

    Draining costs time of its own: a GPU stalls, and llvmpipe, which bins a whole frame before
    rasterizing it tile by tile, must then write the cleared target to memory and read it back
    (measured here: about 5 ms per pass at 1920x1080). So frame times come from frames with
    ``wall_passes = False`` (queries only, the wall clock around the whole frame), and the
    per-pass wall clock from other frames (the benchmark alternates, the viewer samples).
    """

    def __init__(self, ctx):
        self.ctx = ctx
        self.wall_passes = True
        self._queries: dict[str, list] = {}
        self._used: dict[str, int] = {}
        self.times = PassTimes()

    @contextmanager
    def pass_wall_clock(self, on: bool):
        """``wall_passes`` set to ``on`` for a block, restored afterwards."""
        before, self.wall_passes = self.wall_passes, on
        try:
            yield self
        finally:
            self.wall_passes = before

    def release(self) -> None:
        """Give the timer queries back (the last frame's times stay readable). moderngl 5 cannot
        delete a query, so they go to the context's free list (an attribute of the context, gone
        with it), where the next PassTimer of that context takes them: timers made and released
        again and again do not add queries."""
        self.times.gpu_ms  # read them first
        free = _free_queries(self.ctx)
        for pool in self._queries.values():
            free.extend(pool)
        self._queries.clear()
        self._used.clear()

    def begin_frame(self) -> None:
        self.times.gpu_ms  # read the previous frame's queries before they are reused
        self.times = PassTimes()
        self._used.clear()

    def measure(self, name: str):
        return _PassScope(self, name)

    def _query(self, name: str):
        """A query for ``name`` not used yet in this frame (a pass may run twice per frame)."""
        pool = self._queries.setdefault(name, [])
        i = self._used.get(name, 0)
        self._used[name] = i + 1
        if i == len(pool):
            free = _free_queries(self.ctx)
            pool.append(free.pop() if free else self.ctx.query(time=True))
        return pool[i]


def _free_queries(ctx) -> list:
    """Released timer queries of ``ctx``, kept on the context itself (not in a global keyed by it)."""
    free = getattr(ctx, "_dynlight_free_queries", None)
    if free is None:
        free = ctx._dynlight_free_queries = []
    return free


class _PassScope:
    def __init__(self, timer: PassTimer, name: str):
        self.timer, self.name = timer, name

    def __enter__(self):
        self.wall = self.timer.wall_passes
        self.query = self.timer._query(self.name)
        if self.wall:
            self.timer.ctx.finish()
            self.start = time.perf_counter()
        self.query.__enter__()
        return self

    def __exit__(self, *exc):
        self.query.__exit__(*exc)
        t = self.timer.times
        t._pending.append((self.name, self.query))
        if self.wall:
            self.timer.ctx.finish()
            t.wall_ms[self.name] = t.wall_ms.get(self.name, 0.0) + (time.perf_counter() - self.start) * 1e3
        return False


def release_framebuffer(fbo) -> None:
    """Release ``fbo`` without leaving a deleted framebuffer bound.

    moderngl re-binds the current framebuffer after creating one; if that is a deleted object GL
    reports GL_INVALID_OPERATION. So a bound framebuffer is swapped for the default one (binding
    it is valid even in a surfaceless EGL context, where only drawing into it is not).
    """
    ctx = fbo.ctx
    if ctx.fbo is fbo or getattr(ctx.fbo, "glo", None) == fbo.glo:
        (ctx.screen or ctx.detect_framebuffer(0)).use()
    fbo.release()


# --- GL state ---------------------------------------------------------------------------
# Every frame starts from one known state (reset_frame_state) whatever ran before it (another
# library, the HUD, a failed frame); a pass that needs another state sets all of it and puts the
# frame's back when it ends, also when it raises (gl_pass), instead of enable/disable pairs that
# assume what was on before. (moderngl's ctx.scope would do the flags and the framebuffer too, but
# a Scope is a GL object of its own that captures the framebuffer bound when it was made.)
FRAME_FLAGS = moderngl.DEPTH_TEST | moderngl.CULL_FACE


def reset_frame_state(ctx) -> None:
    """The state a frame starts from: depth test and back-face culling on, everything else off
    (blending, ...), default depth and blend functions, filled counter-clockwise front faces."""
    ctx.enable_only(FRAME_FLAGS)
    ctx.cull_face = "back"
    ctx.front_face = "ccw"
    ctx.depth_func = "<"
    ctx.blend_func = moderngl.DEFAULT_BLENDING
    ctx.blend_equation = moderngl.FUNC_ADD
    ctx.wireframe = False
    ctx.polygon_offset = (0.0, 0.0)


@contextmanager
def gl_pass(ctx, fbo, flags: int = FRAME_FLAGS, cull_face: str = "back"):
    """A pass into ``fbo`` with exactly ``flags`` enabled and ``cull_face`` culled; afterwards
    (also after an error) the frame's flags and culling, and the framebuffer bound before it."""
    previous = ctx.fbo
    fbo.use()
    ctx.enable_only(flags)
    ctx.cull_face = cull_face
    try:
        yield fbo
    finally:
        ctx.enable_only(FRAME_FLAGS)
        ctx.cull_face = "back"
        if previous is not None and previous is not fbo:
            previous.use()


@contextmanager
def rows_pass(ctx, fbo, row0: int, row1: int):
    """A full-screen pass (no depth test, no culling: gl_pass with no flags) into rows [row0, row1)
    of ``fbo`` only, by scissor, as the keyframe rebuilds draw a band of rows per frame."""
    with gl_pass(ctx, fbo, flags=0):
        fbo.scissor = (0, row0, fbo.size[0], row1 - row0)
        try:
            yield fbo
        finally:
            fbo.scissor = None


def is_software_renderer(ctx) -> bool:
    renderer = ctx.info.get("GL_RENDERER", "").lower()
    return any(word in renderer for word in ("llvmpipe", "softpipe", "swrast", "software"))
