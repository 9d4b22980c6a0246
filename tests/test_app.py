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
    from viewer.render.modes import MODES

    for mode in MODE_ORDER:
        press(app, Keys.NUMBER_1 + MODES[mode].hotkey - 1)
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
    blur = s.blur
    press(app, Keys.B)
    press(app, Keys.I)
    press(app, Keys.L)
    assert (s.blur, s.implementation, s.light_only) == (not blur, "thesis", True)
    out = capsys.readouterr().out
    assert "blur: off" in out and "implementation: gpu-idct/thesis" in out and "light only: on" in out
    press(app, Keys.NUMBER_4)
    frame(app)
    assert app.label() == "gpu-idct/thesis"
    press(app, Keys.C)
    assert s.compare == ("lerp", "shadowmap")  # the next mode after gpu-idct


def test_g_cycles_the_sigmoid_curves_and_the_hud_and_the_log_name_each(app, tmp_path, capsys):
    s = app.state
    assert s.sigmoid == "monotone"  # the default
    seen = []
    for _ in range(4):
        frame(app)
        seen.append((s.sigmoid, app.status_lines()[2]))
        press(app, Keys.G)
    assert [curve for curve, _ in seen] == ["monotone", "thesis", "off", "monotone"]
    assert "sigmoid monotone (a = " in seen[0][1] and "sigmoid thesis (a = " in seen[1][1]
    assert "sigmoid off" in seen[2][1] and "(a = " not in seen[2][1]
    out = capsys.readouterr().out
    assert "sigmoid: thesis" in out and "sigmoid: off" in out and "sigmoid: monotone" in out
    app.on_close()
    rows = list(csv.DictReader(open(tmp_path / "frames.csv")))
    assert [r["sigmoid"] for r in rows] == ["monotone", "thesis", "off", "monotone"]


def test_noon_status_line_shows_the_curves_a(app):
    s = app.state
    s.phase = 0.5  # noon: the thesis's a = -4.8, the monotone curve's -2
    app.paused = True
    frame(app)
    assert "sigmoid monotone (a = -2.00)" in app.status_lines()[2]
    press(app, Keys.G)
    assert "sigmoid thesis (a = -4.82)" in app.status_lines()[2]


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


def test_every_key_of_the_table_has_its_action(app, capsys):
    from viewer.app import key_table

    keys = key_table()
    codes = [c for k in keys for c in k.codes]
    assert len(codes) == len(set(codes)), "a key code in two rows"
    for k in keys:
        assert (k.action is None) == (not k.codes)
        if k.action is not None:
            assert callable(getattr(app, k.action)), k.action
    # the handler does what the table says: each non-quitting row's first code changes something or logs
    for k in keys:
        if k.action in (None, "quit", "move_camera", "request_screenshot"):
            continue
        press(app, k.codes[0])
        frame(app)
    out = capsys.readouterr().out
    for text in ("mode: nearest", "sun: paused", "phase: ", "speed: x2", "blur: off", "sigmoid: thesis",
                 "implementation: gpu-idct/thesis", "light only: on", "compare: ", "help: on"):
        assert text in out, text


def test_the_readme_hotkey_table_is_the_key_table():
    from pathlib import Path

    from viewer.app import markdown_key_table

    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    table = markdown_key_table()
    lines = readme.splitlines()
    start = lines.index("| key | action |")
    found = []
    for line in lines[start:]:
        if not line.startswith("|"):
            break
        found.append(line)
    assert "\n".join(found) == table, "README's hotkey table differs from viewer.app.key_table():\n" + table


def test_on_screen_help_is_the_key_table(app):
    from viewer.app import key_table

    assert len(app.help_lines) == len(key_table())
    from viewer.render.modes import MODES, mode_order

    keys = [MODES[m].hotkey for m in mode_order()]
    assert app.help_lines[0].startswith(str(keys[0])) and f"{keys[-1]} {mode_order()[-1]}" in app.help_lines[0]
    assert "7 difference" in app.help_lines[0]
    assert any(line.startswith("G") and "monotone -> thesis -> off" in line for line in app.help_lines)
    assert not any("`" in line for line in app.help_lines)


def test_a_mode_registered_later_gets_a_number_key(app, monkeypatch, capsys):
    from viewer.render.modes import MODES
    from viewer.render.modes.base import register
    from viewer.render.modes.lerp import LerpMode

    monkeypatch.setattr("viewer.render.modes.base.MODES", MODES)  # (the same dict, restored below)
    # the last number key, lent for the test by the mode that has it (every key may be taken)
    lent = max((m for m in MODES.values() if m.hotkey is not None), key=lambda m: m.hotkey)
    del MODES[lent.name]

    class ExtraMode(LerpMode):
        name = "extra"
        hotkey = lent.hotkey

    try:
        register(ExtraMode)
        from viewer.app import help_lines, key_table

        assert glfw.KEY_0 + lent.hotkey in key_table()[0].codes and f"{lent.hotkey} extra" in help_lines()[0]
        app.keys = key_table()
        press(app, Keys.NUMBER_1 + lent.hotkey - 1)
        frame(app)
        assert app.mode_name == "extra" and "mode: extra" in capsys.readouterr().out
    finally:
        MODES.pop("extra", None)
        MODES[lent.name] = lent


def test_a_failing_prepare_leaves_no_frame_log_and_is_one_line(view_data, tmp_path, monkeypatch):
    import viewer.app as app_module
    from viewer.errors import UserError
    from viewer.render.modes.shadowmap import ShadowMapMode

    def broken(self):
        raise RuntimeError("shader compile failed\nsecond line of the driver's log")

    monkeypatch.setattr(ShadowMapMode, "prepare", broken)
    logdir = tmp_path / "logs"
    logdir.mkdir()
    options = ViewOptions(data=view_data, mode="shadowmap", frames=3, log_frames=logdir / "frames.csv")
    with pytest.raises(UserError) as caught:
        app_module.run(options, ["--window", "headless", "--backend", "egl", "--size", "64x36"])
    message = str(caught.value)
    assert "\n" not in message and "shadowmap" in message and "shader compile failed" in message
    assert list(logdir.iterdir()) == []  # no temp file, no log
