"""Shared GL helpers: programs from ``shaders/``, the scene mesh, texture uploads, pass timing.

Programs follow moderngl-window's single-file convention: one ``.glsl`` file per program with
``#if defined VERTEX_SHADER`` / ``FRAGMENT_SHADER`` sections, ``#include "name.glsl"`` lines
resolved from ``shaders/include/``, and compile-time sizes passed as ``defines``. Programs are
cached per context by (name, defines), as pyrender does.
"""

from __future__ import annotations

import re
import time
from contextlib import contextmanager

import numpy as np

from viewer.errors import UserError
from viewer.resources import shader_dir

GL_VERSION_REQUIRED = 330  # OpenGL 3.3 core
_INCLUDE = re.compile(r'^\s*#include\s+"([^"]+)"\s*$', re.MULTILINE)
_PROGRAM_CACHE: dict[int, dict] = {}


def check_context(ctx) -> None:
    """One-line error naming what is missing if the context cannot run dynlight."""
    if ctx.version_code < GL_VERSION_REQUIRED:
        raise UserError(f"OpenGL {GL_VERSION_REQUIRED // 100}.{GL_VERSION_REQUIRED % 100 // 10} core is required; "
                        f"this context is {ctx.version_code // 100}.{ctx.version_code % 100 // 10} "
                        f"({ctx.info.get('GL_RENDERER', '?')})")


def _resolve_includes(source: str, seen: tuple = ()) -> str:
    def replace(match):
        name = match.group(1)
        if name in seen:
            raise RuntimeError(f"circular #include of {name}")
        path = shader_dir() / "include" / name
        return _resolve_includes(path.read_text(), seen + (name,))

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
    """A cached moderngl Program from ``shaders/<name>.glsl`` with ``defines``."""
    cache = _PROGRAM_CACHE.setdefault(id(ctx), {})
    key = (name, tuple(sorted((defines or {}).items())))
    if key not in cache:
        cache[key] = ctx.program(vertex_shader=shader_source(name, "VERTEX_SHADER", defines),
                                 fragment_shader=shader_source(name, "FRAGMENT_SHADER", defines))
    return cache[key]


def set_uniform(prog, name: str, value) -> None:
    """Set a uniform if the compiled program kept it (drivers drop unused ones)."""
    if name in prog:
        member = prog[name]
        if isinstance(value, np.ndarray):
            member.write(np.ascontiguousarray(value, dtype="f4").tobytes())
        else:
            member.value = value


class SceneMesh:
    """The scene as one indexed, interleaved vertex buffer: position, normal, lightmap UV, albedo.

    Corners with the same attributes are merged, so a vertex shared by several triangles runs
    the vertex shader once (it matters on software rasterizers, where vertex work is CPU work);
    corners that differ in any attribute (a cube's edges) stay apart, so per-face data is exact.
    """

    FORMAT = "3f 3f 2f 3f"
    ATTRIBUTES = ("in_position", "in_normal", "in_lightmap_uv", "in_albedo")

    def __init__(self, ctx, scene, uv: np.ndarray):
        if uv.shape != (len(scene.faces), 3, 2):
            raise UserError(f"the bake's UVs are for {uv.shape[0]} triangles but scene {scene.name!r} has "
                            f"{len(scene.faces)}: bake it again")
        positions = scene.positions[scene.faces].reshape(-1, 3)
        normals = scene.normals[scene.faces].reshape(-1, 3)
        albedo = np.repeat(scene.albedo[scene.face_object], 3, axis=0)
        corners = np.ascontiguousarray(np.hstack([positions, normals, uv.reshape(-1, 2), albedo]).astype("f4"))
        records = corners.view(np.dtype((np.void, corners.dtype.itemsize * corners.shape[1]))).ravel()
        _, first, inverse = np.unique(records, return_index=True, return_inverse=True)
        self.vertex_count = len(first)
        self.index_count = len(corners)
        self.buffer = ctx.buffer(corners[first].tobytes())
        self.index_buffer = ctx.buffer(inverse.astype("u4").ravel().tobytes())
        self.ctx = ctx
        self._vaos: dict[int, object] = {}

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
        self.vao(prog).render()

    def release(self):
        for vao in self._vaos.values():
            vao.release()
        self._vaos.clear()
        self.buffer.release()
        self.index_buffer.release()


def texture_array_rgb(ctx, layers: np.ndarray, dtype: str = "f1", filtered: bool = True):
    """(L, H, W, 3) array -> a sampler2DArray texture (row 0 = v = 0). dtype 'f1' uint8 or 'f2'."""
    n, h, w, c = layers.shape
    np_dtype = {"f1": np.uint8, "f2": np.float16, "f4": np.float32}[dtype]
    tex = ctx.texture_array((w, h, n), c, np.ascontiguousarray(layers, dtype=np_dtype).tobytes(),
                            dtype=dtype, alignment=1)
    tex.filter = (ctx.LINEAR, ctx.LINEAR) if filtered else (ctx.NEAREST, ctx.NEAREST)
    tex.repeat_x = tex.repeat_y = False
    return tex


def texture_2d(ctx, image: np.ndarray, dtype: str = "f1", filtered: bool = True):
    """(H, W, C) array -> a 2D texture (row 0 = v = 0)."""
    h, w = image.shape[:2]
    c = 1 if image.ndim == 2 else image.shape[2]
    np_dtype = {"f1": np.uint8, "f2": np.float16, "f4": np.float32}[dtype]
    tex = ctx.texture((w, h), c, np.ascontiguousarray(image, dtype=np_dtype).tobytes(), dtype=dtype, alignment=1)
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
            pool.append(self.ctx.query(time=True))
        return pool[i]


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


_PARKING: dict[int, object] = {}


def release_framebuffer(fbo) -> None:
    """Release ``fbo`` without leaving a deleted framebuffer bound.

    moderngl re-binds the current framebuffer after creating one; if that is a deleted object
    (or the default framebuffer of a surfaceless EGL context) GL reports GL_INVALID_OPERATION.
    So a bound framebuffer is swapped for a 1x1 parking one first.
    """
    ctx = fbo.ctx
    if ctx.fbo is fbo or getattr(ctx.fbo, "glo", None) == fbo.glo:
        if id(ctx) not in _PARKING:
            tex = ctx.texture((1, 1), 4)
            _PARKING[id(ctx)] = (tex, ctx.framebuffer([tex]))
        _PARKING[id(ctx)][1].use()
    fbo.release()


def is_software_renderer(ctx) -> bool:
    renderer = ctx.info.get("GL_RENDERER", "").lower()
    return any(word in renderer for word in ("llvmpipe", "softpipe", "swrast", "software"))
