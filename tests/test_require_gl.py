"""DYNLIGHT_REQUIRE_GL (set by .ci/run): a missing EGL context or a missing Xvfb/xdotool fails the
GL tests instead of skipping them, so that CI cannot pass with the GPU suite skipped."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from tests.conftest import REQUIRE_GL, ROOT, skip_or_fail

GL_TEST = "tests/render/test_glsl.py::test_srgb_glsl_matches_python"  # the session's EGL context, no bake
WINDOW_TEST = "tests/test_window.py"


def run_pytest(test: str, require: bool, *args, **env) -> subprocess.CompletedProcess:
    full = {k: v for k, v in os.environ.items() if k != REQUIRE_GL}
    full.update(env)
    if require:
        full[REQUIRE_GL] = "1"
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-rfEs", *args, test],
                          cwd=ROOT, env=full, capture_output=True, text=True, timeout=300)


NO_EGL_PLUGIN = """
import moderngl


def _no_context(*args, **kwargs):
    raise Exception("EGL made unavailable by tests/test_require_gl.py")


moderngl.create_standalone_context = _no_context
"""


@pytest.mark.parametrize("require", [False, True])
def test_missing_egl_skips_or_fails(require, tmp_path):
    (tmp_path / "no_egl_plugin.py").write_text(NO_EGL_PLUGIN)  # loaded by pytest before any fixture runs
    pythonpath = os.pathsep.join(p for p in (str(tmp_path), str(ROOT), os.environ.get("PYTHONPATH")) if p)
    proc = run_pytest(GL_TEST, require, "-p", "no_egl_plugin", PYTHONPATH=pythonpath)
    out = proc.stdout + proc.stderr
    if require:
        assert proc.returncode == 1 and "1 error" in out and "no headless EGL" in out and REQUIRE_GL in out, out
    else:
        assert proc.returncode == 0 and "1 skipped" in out and "no headless EGL" in out, out


@pytest.mark.parametrize("require", [False, True])
def test_missing_xvfb_skips_or_fails(require, tmp_path):
    proc = run_pytest(WINDOW_TEST, require, PATH=str(tmp_path))  # no Xvfb, no xdotool on this PATH
    out = proc.stdout + proc.stderr
    if require:
        assert proc.returncode == 1 and "1 error" in out and "Xvfb" in out, out
    else:
        assert proc.returncode == 0 and "1 skipped" in out, out


def test_the_gl_test_runs_where_egl_works():
    """The same test with EGL left alone passes (so the cases above fail for the reason given)."""
    proc = run_pytest(GL_TEST, require=True)
    if proc.returncode != 0 and "no headless EGL" in proc.stdout:
        skip_or_fail("no EGL on this machine")  # then test_missing_egl_skips_or_fails covers it alone
    assert proc.returncode == 0 and "1 passed" in proc.stdout, proc.stdout + proc.stderr
