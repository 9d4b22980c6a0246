"""One real-window smoke test: GLFW under Xvfb, driven by xdotool keys."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest

from tests.conftest import skip_or_fail


@pytest.fixture
def xvfb():
    if not (shutil.which("Xvfb") and shutil.which("xdotool")):
        skip_or_fail("needs Xvfb and xdotool (apt-get install xvfb xdotool; .ci/run does)")
    proc = subprocess.Popen(["Xvfb", "-displayfd", "1", "-screen", "0", "1024x768x24", "-nolisten", "tcp"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    display = ":" + proc.stdout.readline().strip()
    yield display
    proc.terminate()
    proc.wait(timeout=10)


def xdotool(display, *args):
    return subprocess.run(["xdotool", *args], capture_output=True, text=True, env={**os.environ, "DISPLAY": display},
                          timeout=30)


def test_glfw_window_switches_modes_and_saves_a_screenshot(xvfb, tmp_path):
    env = {**os.environ, "DISPLAY": xvfb, "DYNLIGHT_CACHE_DIR": str(tmp_path / "cache")}
    viewer = subprocess.Popen([sys.executable, "-m", "viewer", "view", "--window", "glfw", "--resolution", "64",
                               "--samples", "16", "--size", "320x240", "--quiet", "--mode", "lerp"],
                              cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        window = ""
        while time.monotonic() < deadline and viewer.poll() is None:
            found = xdotool(xvfb, "search", "--name", "^dynlight")
            if found.returncode == 0 and found.stdout.strip():
                window = found.stdout.split()[0]
                break
            time.sleep(0.5)
        assert window, f"no dynlight window appeared: {viewer.stderr.read() if viewer.poll() is not None else ''}"
        time.sleep(1.0)
        xdotool(xvfb, "windowfocus", "--sync", window)
        for key in ("3", "g", "5", "p"):
            xdotool(xvfb, "key", "--window", window, key)
            time.sleep(1.0)
        xdotool(xvfb, "key", "--window", window, "Escape")
        out, err = viewer.communicate(timeout=60)
    finally:
        if viewer.poll() is None:
            viewer.kill()
    assert viewer.returncode == 0, err
    assert "mode: lerp" in out and "mode: cpu-idct" in out and "mode: shadowmap" in out, out
    assert "sigmoid: thesis" in out, out  # G: monotone (the default) -> thesis
    shots = list(tmp_path.glob("dynlight-shadowmap-*.png"))
    assert len(shots) == 1, out
    from PIL import Image

    image = np.asarray(Image.open(shots[0]))
    assert image.shape[2] == 3 and image.std() > 5, "the screenshot is blank"
