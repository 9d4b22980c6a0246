"""The viewer's memory, mode by mode.

On a software rasterizer (llvmpipe) textures live in system memory, so the resident set is what
the viewer costs in RAM *and* in "GPU" memory; on a real GPU it is the CPU side alone.

    python -m viewer.bench.probe [--scene thesis-room] [--size 1280x720]

renders the default mode, then every other mode, headless, and prints the resident set after each
(it reads the scene's bake and encodings from the cache, baking them on first use as `view` does).
docs/performance.md has the figures measured.
"""

from __future__ import annotations

import sys


def _mb(n: int | None) -> str:
    return "n/a" if n is None else f"{n / 2**20:,.0f} MiB"


def probe(scene: str = "thesis-room", size=(1280, 720), frames: int = 3, log=print) -> dict:
    """Resident bytes after loading, after the default mode (gpu-idct/fast), after each other
    mode in turn (then each with the blur off) and after releasing the renderer; returns
    {stage: (resident, peak)}."""
    import gc

    from viewer.budget import peak_resident_bytes, process_resident_bytes
    from viewer.headless import Offscreen, create_context
    from viewer.pipeline import load_view_data
    from viewer.render.camera import camera_for_scene
    from viewer.render.modes import MODES, FrameState
    from viewer.render.renderer import Renderer

    out = {}

    def stage(name):
        gc.collect()
        out[name] = (process_resident_bytes(), peak_resident_bytes())
        log(f"{name:<24} resident {_mb(out[name][0]):>12}   peak {_mb(out[name][1]):>12}")

    stage("start")
    ctx = create_context()
    stage("context")
    data = load_view_data(scene, progress=False, log=lambda *_: None)
    stage("loaded")
    renderer = Renderer(ctx, data)
    target = Offscreen(ctx, size)
    view_proj = camera_for_scene(data.scene).view_proj(size[0] / size[1])

    def run(mode, blur=True):
        base, _, impl = mode.partition("/")
        for i in range(1 if impl == "thesis" else frames):
            state = FrameState(phase=0.3 + i * 1e-3, blur=blur, implementation=impl or "fast")
            renderer.frame(base, state, view_proj, target.fbo)
        ctx.finish()

    run("gpu-idct/fast")
    stage("default mode")
    names = [m for m in MODES if m != "gpu-idct"] + ["gpu-idct/thesis"]
    for mode in names:
        run(mode)
        stage(f"+ {mode}")
    for mode in ["gpu-idct/fast", "cpu-idct", "gpu-idct/thesis"]:
        run(mode, blur=False)
        stage(f"+ {mode} (no blur)")
    out["every mode"] = out[f"+ {mode} (no blur)"]
    target.release()
    renderer.release()
    stage("renderer released")
    return out


def main(argv=None) -> int:
    import argparse

    from viewer.headless import parse_size

    parser = argparse.ArgumentParser(prog="python -m viewer.bench.probe", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scene", default="thesis-room")
    parser.add_argument("--size", default="1280x720")
    args = parser.parse_args(argv)
    probe(args.scene, parse_size(args.size))
    return 0


if __name__ == "__main__":
    sys.exit(main())
