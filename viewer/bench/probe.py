"""The viewer's memory, mode by mode (the process's memory readers are viewer/budget.py's).

On a software rasterizer (llvmpipe) textures live in system memory, so the resident set is what
the viewer costs in RAM *and* in "GPU" memory; on a real GPU it is the CPU side alone.

    python -m viewer.bench.probe [--scene thesis-room] [--size 1280x720] [--per-mode]

renders the default mode, then every other mode, headless, each leaving the one before as the
hotkeys do, and prints the resident set after each and each step's first frame (it reads the
scene's bake and encodings from the cache, baking them on first use as `view` does); --per-mode
prints what each mode holds drawn and once evicted, one mode at a time (per_mode).

docs/viewer.md ("Memory") has the figures measured.
"""

from __future__ import annotations

import sys

from viewer.budget import peak_resident_bytes
from viewer.budget import release_freed_heap as trim_heap
from viewer.budget import process_resident_bytes as resident_bytes


def _mb(n: int | None) -> str:
    return "n/a" if n is None else f"{n / 2**20:,.0f} MiB"


def _setup(scene: str, size):
    from viewer.headless import Offscreen, create_context
    from viewer.pipeline import load_view_data
    from viewer.render.camera import camera_for_scene

    ctx = create_context()
    data = load_view_data(scene, progress=False, log=lambda *_: None)
    target = Offscreen(ctx, size)
    view_proj = camera_for_scene(data.scene).view_proj(size[0] / size[1])
    return ctx, data, target, view_proj


def _run(renderer, target, view_proj, mode, frames=3, blur=True) -> float:
    """``frames`` frames of ``mode`` ('name' or 'name/impl'); returns the first one's wall ms (what a
    hotkey waits for: a first use, or a return after a leave)."""
    import time

    from viewer.render.modes import FrameState

    base, _, impl = mode.partition("/")
    first = None
    for i in range(1 if impl == "thesis" else frames):
        t0 = time.perf_counter()
        state = FrameState(phase=0.3 + i * 1e-3, blur=blur, implementation=impl or "fast")
        renderer.frame(base, state, view_proj, target.fbo)
        renderer.ctx.finish()
        first = (time.perf_counter() - t0) * 1e3 if first is None else first
    return first


UNITS = 8  # texture units a mode binds at most


def _rebind_units(ctx, fbo) -> None:
    """Draw one full-screen triangle sampling a 1x1 texture on each of the first UNITS units: llvmpipe
    frees a released texture only once no draw's state refers to it any more, which the next mode's
    first frame does in the viewer."""
    prog = ctx.program(
        vertex_shader="#version 330\nvoid main() { gl_Position = vec4(vec2(gl_VertexID % 2, gl_VertexID / 2)"
                      " * 4.0 - 1.0, 0.0, 1.0); }",
        fragment_shader="#version 330\nuniform sampler2D u_t[%d];\nout vec4 f;\nvoid main() { f = vec4(0.0);%s }"
                        % (UNITS, "".join(f" f += texture(u_t[{i}], vec2(0.5));" for i in range(UNITS))))
    tex = ctx.texture((1, 1), 4)
    vao = ctx.vertex_array(prog, [])
    for unit in range(UNITS):
        tex.use(unit)
    prog["u_t"].value = list(range(UNITS))
    fbo.use()
    vao.render(vertices=3)
    ctx.finish()
    for obj in (vao, tex, prog):
        obj.release()


def probe(scene: str = "thesis-room", size=(1280, 720), frames: int = 3, log=print) -> dict:
    """Resident bytes after loading, after the default mode, after each other mode in turn (each
    leaving the one before, as the hotkeys do; then each DCT mode with the blur off) and after
    releasing the renderer; returns {stage: (resident, peak)}. The log also gives each step's first
    frame in ms (a first use or a return)."""
    import gc

    from viewer.render.modes import MODES, default_mode
    from viewer.render.renderer import Renderer

    out = {}

    def stage(name, ms=None):
        gc.collect()
        out[name] = (resident_bytes(), peak_resident_bytes())
        log(f"{name:<28} resident {_mb(out[name][0]):>12}   peak {_mb(out[name][1]):>12}"
            + ("" if ms is None else f"   first frame {ms:8.1f} ms"))

    stage("start")
    ctx, data, target, view_proj = _setup(scene, size)
    stage("loaded")
    renderer = Renderer(ctx, data)
    first = default_mode(data.bake.keys())
    stage("default mode", _run(renderer, target, view_proj, first, frames))
    names = [m for m in MODES if m not in (first, "gpu-idct")] + ["gpu-idct/fast", "gpu-idct/thesis"]
    for mode in names:
        stage(f"+ {mode}", _run(renderer, target, view_proj, mode, frames))
    for mode in ["gpu-idct/fast", "cpu-idct", "gpu-idct/thesis"]:
        stage(f"+ {mode} (no blur)", _run(renderer, target, view_proj, mode, frames, blur=False))
    out["every mode"] = out[f"+ {mode} (no blur)"]
    target.release()
    renderer.release()
    stage("renderer released")
    return out


def per_mode(scene: str = "thesis-room", size=(1280, 720), modes=None, frames: int = 3, log=print) -> dict:
    """What each mode holds, one mode at a time on a fresh renderer: the resident bytes it adds once
    drawn (after prepare and its first frames) and once evicted (Renderer.leave), the GPU bytes it
    reports as drawn, the bytes the eviction freed as uploaded or allocated (Renderer.holding: exact,
    where llvmpipe may give a texture's pages back only some frames later, so that "left" can lag),
    and the first frame's ms when it is drawn first and when it is drawn again after the eviction.
    The heap is trimmed before each reading (trim_heap). Returns {mode: {"drawn", "left", "gpu",
    "freed": bytes, "first_ms", "return_ms": ms}}."""
    import gc

    from viewer.bench.memory import mode_gpu_bytes
    from viewer.render.modes import benchmarked_modes
    from viewer.render.renderer import Renderer

    ctx, data, target, view_proj = _setup(scene, size)
    out = {}

    def rss():
        gc.collect()
        trim_heap()
        return resident_bytes() or 0

    log(f"{'mode':<18} {'drawn':>10} {'left':>10} {'GPU bytes':>10} {'freed':>10} {'first ms':>9} {'return ms':>9}")
    for mode in modes or benchmarked_modes():
        renderer = Renderer(ctx, data)
        base = rss()
        first = _run(renderer, target, view_proj, mode, frames)
        drawn = rss() - base
        gpu = mode_gpu_bytes(data, renderer, mode)
        held = renderer.holding(mode.partition("/")[0])
        renderer.leave(mode.partition("/")[0])
        _rebind_units(ctx, target.fbo)  # as the next mode's frame would
        left = rss() - base
        again = _run(renderer, target, view_proj, mode, 1)
        renderer.release()
        _rebind_units(ctx, target.fbo)
        out[mode] = {"drawn": drawn, "left": left, "gpu": gpu, "freed": held, "first_ms": first, "return_ms": again}
        log(f"{mode:<18} {_mb(drawn):>10} {_mb(left):>10} {_mb(gpu):>10} {_mb(held):>10} {first:9.0f} {again:9.0f}")
    target.release()
    return out


def main(argv=None) -> int:
    import argparse

    from viewer.headless import parse_size

    parser = argparse.ArgumentParser(prog="python -m viewer.bench.probe", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scene", default="thesis-room")
    parser.add_argument("--size", default="1280x720")
    parser.add_argument("--per-mode", action="store_true",
                        help="what each mode holds drawn and left, one at a time on a fresh renderer")
    args = parser.parse_args(argv)
    (per_mode if args.per_mode else probe)(args.scene, parse_size(args.size))
    return 0


if __name__ == "__main__":
    sys.exit(main())
