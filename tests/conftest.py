"""Shared fixtures: small bakes (GL-free) and one place that makes headless GL contexts."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from viewer.bake.bakefile import read_bake

ROOT = Path(__file__).resolve().parent.parent

# Small bakes: fast, yet fine enough for analytic shadow checks.
SMALL_RESOLUTION = 128  # texels per side
SMALL_SAMPLES = 16


def run_cli(*args, env=None, cwd=None, timeout=300):
    """Run ``python -m viewer ARGS`` in a subprocess; returns CompletedProcess (text)."""
    full_env = dict(os.environ)
    full_env.update(env or {})
    return subprocess.run([sys.executable, "-m", "viewer", *map(str, args)], capture_output=True, text=True,
                          env=full_env, cwd=cwd, timeout=timeout)


@pytest.fixture(scope="session")
def small_bake_path(tmp_path_factory) -> Path:
    """thesis-room at 128x128 texels, 16 samples, direct light only (--bounces 0: the tests of the
    sun's and the sky's light read it back exactly), baked once through the CLI."""
    out = tmp_path_factory.mktemp("bake") / "thesis-room-128.npz"
    proc = run_cli("bake", "--scene", "thesis-room", "--resolution", SMALL_RESOLUTION,
                   "--samples", SMALL_SAMPLES, "--bounces", "0", "--quiet", "--out", out)
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.fixture(scope="session")
def small_bake(small_bake_path):
    """(meta, arrays) of the small bake."""
    return read_bake(small_bake_path)


REQUIRE_GL = "DYNLIGHT_REQUIRE_GL"


def gl_required() -> bool:
    """True where ``DYNLIGHT_REQUIRE_GL`` is set (to anything but "" or "0"): .ci/run sets it, so
    that CI cannot pass with the GL tests skipped."""
    return os.environ.get(REQUIRE_GL, "") not in ("", "0")


def skip_or_fail(reason: str) -> None:
    """Skip the test for a missing GL context or display tool, or fail it where GL is required."""
    if gl_required():
        pytest.fail(f"{reason} ({REQUIRE_GL} is set: GL tests must run, not skip)", pytrace=False)
    pytest.skip(reason)


@pytest.fixture(scope="session")
def gl_context():
    """One headless EGL context for the whole session (the moderngl test-suite pattern)."""
    try:
        import moderngl

        ctx = moderngl.create_standalone_context(require=330, backend="egl")
    except Exception as exc:  # noqa: BLE001
        skip_or_fail(f"no headless EGL OpenGL 3.3 context: {exc}")
    yield ctx
    ctx.release()


def make_current(ctx) -> None:
    """Make ``ctx`` the current context: other tests (the app's headless window) create their own,
    and GL calls go to whichever is current, whatever object they are made through."""
    ctx.__enter__()


@pytest.fixture
def ctx(gl_context):
    """The session context; fails the test on any GL error before or after it."""
    make_current(gl_context)
    assert gl_context.error == "GL_NO_ERROR", "GL error left over before the test"
    yield gl_context
    error = gl_context.error
    assert error == "GL_NO_ERROR", f"GL error during the test: {error}"


def decode_green(samples: np.ndarray) -> np.ndarray:
    from viewer.color import decode_u8

    return decode_u8(samples[..., 1])


def make_view_data(bake_meta, bake_arrays, keep, quantizer="affine8", scene=None):
    """ViewData built in memory (no cache): the bake plus its plain and blur5 DCT encodings.
    ``scene``: the scene it was baked from (default: the built-in scene the meta names)."""
    from viewer.pipeline import ViewData
    from viewer.scene import builtin_scene

    data = ViewData(scene=scene or builtin_scene(bake_meta["scene"]), bake_meta=bake_meta, bake=bake_arrays,
                    dct_options={"K": keep, "quantizer": quantizer})
    for prefilter in ("none", "blur5"):  # encoded up front, as the tests' renderers share them
        data.dct(prefilter)
    return data


@pytest.fixture(scope="session")
def view_data(small_bake):
    meta, arrays = small_bake
    return make_view_data(meta, arrays, keep=16)


@pytest.fixture(scope="session")
def renderer(gl_context, view_data):
    from viewer.render.renderer import Renderer

    make_current(gl_context)
    r = Renderer(gl_context, view_data)
    yield r
    r.release()
