"""Regenerate the golden images of tests/render/test_golden.py.

    python tests/golden/regenerate.py

Renders each golden case headless (EGL) from a fresh small bake and overwrites the PNGs here.
Look at the images (and at `git diff --stat`) before committing them.
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent.parent))

# (file name, mode, phase): shared with tests/render/test_golden.py
CASES = [
    ("lerp-0.35.png", "lerp", 0.35),
    ("gpu-idct-fast-0.35.png", "gpu-idct/fast", 0.35),
    ("shadowmap-0.70.png", "shadowmap", 0.70),
]
SIZE = (192, 108)
BAKE_ARGS = ["--scene", "thesis-room", "--resolution", "128", "--samples", "16"]


def render_cases(bake_path: Path, ctx=None) -> dict:
    """{file name: (H, W, 3) uint8} for every case, from the bake file at ``bake_path``."""
    import moderngl

    from tests.conftest import make_view_data
    from viewer.bake.bakefile import read_bake
    from viewer.headless import render_image
    from viewer.render.modes import FrameState
    from viewer.render.renderer import Renderer

    meta, arrays = read_bake(bake_path)
    ctx = ctx or moderngl.create_standalone_context(require=330, backend="egl")
    renderer = Renderer(ctx, make_view_data(meta, arrays, keep=16))
    images = {name: render_image(renderer, mode, FrameState(phase=phase), SIZE)[0] for name, mode, phase in CASES}
    renderer.release()
    return images


def main() -> None:
    from PIL import Image

    from viewer.cli import main as dynlight

    with tempfile.TemporaryDirectory() as tmp:
        bake = Path(tmp) / "golden.npz"
        assert dynlight(["bake", *BAKE_ARGS, "--quiet", "--out", str(bake)]) == 0
        for name, image in render_cases(bake).items():
            Image.fromarray(image).save(HERE / name)
            print(f"wrote {HERE / name}")


if __name__ == "__main__":
    main()
