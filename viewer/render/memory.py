"""The process's resident memory, for the benchmark's memory table and the memory probe.

On a software rasterizer (llvmpipe) textures live in system memory, so the resident set is what
the viewer costs in RAM *and* in "GPU" memory; on a real GPU it is the CPU side alone.

    python -m viewer.render.memory [--scene thesis-room] [--size 1280x720]

renders the default mode, then every mode, headless, and prints the resident set after each
(it reads the scene's bake and encodings from the cache, baking them on first use as `view` does).
"""

from __future__ import annotations

import os
import sys


def resident_bytes() -> int | None:
    """The resident set size of this process now, in bytes (Linux: /proc/self/statm); None where
    the platform does not tell (the peak of resource.getrusage is not the current size)."""
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return None


def peak_resident_bytes() -> int | None:
    """The highest resident set size of this process so far, in bytes (Linux: VmHWM); None where
    unknown."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


def _mb(n: int | None) -> str:
    return "n/a" if n is None else f"{n / 2**20:,.0f} MiB"


def probe(scene: str = "thesis-room", size=(1280, 720), frames: int = 3, log=print) -> dict:
    """Resident bytes after loading, after the default mode (gpu-idct/fast) and after every mode;
    returns {stage: (resident, peak)}."""
    from viewer.headless import Offscreen, create_context, render_image
    from viewer.pipeline import load_view_data
    from viewer.render.modes import MODES, FrameState
    from viewer.render.renderer import Renderer

    out = {"start": (resident_bytes(), peak_resident_bytes())}
    ctx = create_context()
    out["context"] = (resident_bytes(), peak_resident_bytes())
    data = load_view_data(scene, progress=False, log=lambda *_: None)
    out["loaded"] = (resident_bytes(), peak_resident_bytes())
    renderer = Renderer(ctx, data)
    target = Offscreen(ctx, size)

    def run(mode):
        for i in range(frames):
            render_image(renderer, mode, FrameState(phase=0.3 + i * 1e-3), size, target=target)

    run("gpu-idct/fast")
    out["default mode"] = (resident_bytes(), peak_resident_bytes())
    names = [m for m in MODES if m != "gpu-idct"] + ["gpu-idct/fast", "gpu-idct/thesis"]
    for blur in (True, False):
        for mode in names:
            base = "gpu-idct" if mode.startswith("gpu-idct") else mode
            for i in range(1 if mode.endswith("thesis") else frames):
                impl = mode.partition("/")[2] or "fast"
                renderer.frame(base, FrameState(phase=0.3 + i * 1e-3, blur=blur, implementation=impl),
                               _view_proj(renderer, size), target.fbo)
            ctx.finish()
    out["every mode"] = (resident_bytes(), peak_resident_bytes())
    target.release()
    renderer.release()
    out["released"] = (resident_bytes(), peak_resident_bytes())
    for stage, (rss, peak) in out.items():
        log(f"{stage:<14} resident {_mb(rss):>12}   peak {_mb(peak):>12}")
    return out


def _view_proj(renderer, size):
    from viewer.render.camera import camera_for_scene

    return camera_for_scene(renderer.data.scene).view_proj(size[0] / size[1])


def main(argv=None) -> int:
    import argparse

    from viewer.headless import parse_size

    parser = argparse.ArgumentParser(prog="python -m viewer.render.memory", description=__doc__.split("\n\n")[0])
    parser.add_argument("--scene", default="thesis-room")
    parser.add_argument("--size", default="1280x720")
    args = parser.parse_args(argv)
    probe(args.scene, parse_size(args.size))
    return 0


if __name__ == "__main__":
    sys.exit(main())
