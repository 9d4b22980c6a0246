"""The interactive app frame by frame in a headless window: hotkeys, HUD, frame log."""

from __future__ import annotations

import csv

import glfw
import numpy as np
import pytest
from moderngl_window import create_window_config_instance
from moderngl_window.context.glfw.keys import Keys

from viewer.app import DynlightApp, ViewOptions
from viewer.render.modes import MODE_ORDER


@pytest.fixture
def app(view_data, tmp_path, capsys):
    DynlightApp.options = ViewOptions(data=view_data, mode="lerp", phase=0.3, log_frames=tmp_path / "frames.csv",
                                      screenshot_dir=tmp_path)
    config = create_window_config_instance(DynlightApp, args=["--window", "headless", "--backend", "egl",
                                                              "--size", "200x120"])
    yield config
    config.on_close()
    config.renderer.release()
    config.wnd.destroy()


def press(app, key):
    app.wnd.key_event_func(key, Keys.ACTION_PRESS, app.wnd.modifiers)
    app.wnd.key_event_func(key, Keys.ACTION_RELEASE, app.wnd.modifiers)


def frame(app, dt=1 / 60):
    app.wnd.use()
    app.wnd.render(0.0, dt)
    assert app.ctx.error == "GL_NO_ERROR"


def test_number_keys_switch_modes(app, capsys):
    for index, mode in enumerate(MODE_ORDER):
        press(app, Keys.NUMBER_1 + index)
        frame(app)
        assert app.mode_name == mode
    out = capsys.readouterr().out
    assert "mode: gpu-idct/fast" in out and "mode: shadowmap" in out and "mode: split: lerp | gpu-idct/fast" in out


def test_space_pauses_and_arrows_scrub(app, capsys):
    frame(app, dt=1.0)
    moving = app.state.phase
    assert moving == pytest.approx(0.3 + 1.0 / 64.0)
    press(app, Keys.SPACE)
    assert app.paused and "sun: paused" in capsys.readouterr().out
    frame(app, dt=1.0)
    assert app.state.phase == moving
    press(app, Keys.RIGHT)
    step = 0.25 / app.renderer.data.samples
    assert app.state.phase == pytest.approx(moving + step)
    press(app, Keys.LEFT)
    press(app, Keys.LEFT)
    assert app.state.phase == pytest.approx(moving - step)
    assert capsys.readouterr().out.count("phase: ") == 3


def test_speed_keys(app, capsys):
    press(app, Keys.EQUAL)
    assert app.speed == 2.0
    press(app, glfw.KEY_KP_ADD)
    assert app.speed == 4.0
    for _ in range(10):
        press(app, Keys.MINUS)
    assert app.speed == 0.25
    frame(app, dt=1.0)
    assert "speed: x2" in capsys.readouterr().out


def test_toggles(app, capsys):
    s = app.state
    blur, sigmoid = s.blur, s.sigmoid
    press(app, Keys.B)
    press(app, Keys.G)
    press(app, Keys.I)
    press(app, Keys.L)
    assert (s.blur, s.sigmoid, s.implementation, s.light_only) == (not blur, not sigmoid, "thesis", True)
    out = capsys.readouterr().out
    assert "blur: off" in out and "sigmoid: off" in out and "implementation: gpu-idct/thesis" in out
    press(app, Keys.NUMBER_4)
    frame(app)
    assert app.label() == "gpu-idct/thesis"
    press(app, Keys.C)
    assert s.compare == ("lerp", "shadowmap")  # the next mode after gpu-idct


def test_screenshot_help_and_quit(app, tmp_path, capsys):
    frame(app)
    press(app, Keys.P)
    assert not list(tmp_path.glob("dynlight-*.png"))  # taken at the end of the next frame
    frame(app)
    shots = list(tmp_path.glob("dynlight-*.png"))
    assert len(shots) == 1
    from PIL import Image

    image = np.asarray(Image.open(shots[0]))
    assert image.shape == (120, 200, 3) and image.std() > 5
    press(app, Keys.H)
    assert app.hud.show_help
    hud = np.asarray(app.hud.draw_image(app.status_lines(), ["Space pause"]))
    assert hud.shape[1] > 100 and hud[..., 3].max() == 255  # drawn text
    press(app, Keys.ESCAPE)
    assert app.wnd.is_closing
    out = capsys.readouterr().out
    assert "screenshot: " in out and "help: on" in out and "quit" in out


def test_frame_log_has_a_row_per_frame(app, tmp_path):
    for _ in range(4):
        frame(app)
    press(app, Keys.NUMBER_5)
    frame(app)
    app.on_close()
    rows = list(csv.DictReader(open(tmp_path / "frames.csv")))
    assert [r["frame"] for r in rows] == ["0", "1", "2", "3", "4"]
    assert rows[0]["mode"] == "lerp" and rows[-1]["mode"] == "shadowmap"
    assert float(rows[-1]["gpu_shadow_ms"]) >= 0 and float(rows[-1]["wall_ms"]) > 0
    assert rows[0]["gpu_shadow_ms"] == ""  # lerp has no shadow pass
    # the per-pass wall clock is sampled (it drains the pipeline): frame 0 has it, frame 1 not
    assert float(rows[0]["wall_scene_ms"]) > 0 and rows[1]["wall_scene_ms"] == ""
    assert [r["pass_wall"] for r in rows] == ["1", "0", "0", "0", "0"]
    assert all(float(r["gpu_scene_ms"]) >= 0 for r in rows)
    assert float(rows[1]["phase"]) > float(rows[0]["phase"])
