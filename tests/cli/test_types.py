"""viewer/cli/types.py, the argument types, and what the parser writes from the registries."""

from __future__ import annotations

import argparse
import math
import subprocess
import sys

import pytest

from viewer.cli import build_parser, types


def _bad(fn, text, message):
    with pytest.raises(argparse.ArgumentTypeError, match=message):
        fn(text)


def test_numbers():
    assert types.positive_int("7") == 7 and types.integer("-3") == -3 and types.number("-1e-3") == -0.001
    _bad(types.positive_int, "0", "positive"), _bad(types.positive_int, "2.5", "integer")
    _bad(types.integer, "many", "integer"), _bad(types.number, "x", "number")
    assert math.isnan(types.number("nan"))  # the settings that take a number check its range


def test_phase_and_phases():
    assert types.phase("0") == 0.0 and types.phase("0.999") == 0.999
    for text in ("1", "1.5", "-0.1", "nan", "inf"):
        _bad(types.phase, text, r"\[0, 1\)")
    _bad(types.phase, "noon", "number")
    assert types.phases("0.1,0.5") == (0.1, 0.5)
    _bad(types.phases, "0.1,x", "comma-separated")
    _bad(types.phases, ",".join(["0.1"] * (types.MAX_PHASES + 1)), f"1 to {types.MAX_PHASES}")
    _bad(types.phases, "0.1,1.0", r"\[0, 1\)")


def test_size():
    assert types.size("1920x1080") == (1920, 1080) and types.size("64X36") == (64, 36)
    for text in ("big", "64x", "64x36x2", "1.5x2"):
        _bad(types.size, text, "WxH")
    _bad(types.size, "0x10", "between"), _bad(types.size, f"{types.MAX_SIDE + 1}x1", "between")


def test_mode():
    from viewer.render.modes import shot_modes

    for name in shot_modes():
        assert types.mode(name) == name
    for text in ("raytrace", "gpu-idct/", "lerp/fast", "gpu-idct/other"):
        _bad(types.mode, text, "unknown mode")


def test_camera():
    assert types.camera("-120,40,12") == (-120.0, 40.0, 12.0)
    assert types.camera("0,-90,1,-1,2,3") == (0.0, -90.0, 1.0, -1.0, 2.0, 3.0)
    for text in ("1,2", "1,2,3,4", "a,b,c"):
        _bad(types.camera, text, "yaw,pitch,distance")
    for text in ("0,30,-1", "0,30,0", "0,91,5", "nan,30,5", "0,30,5,inf,0,0"):
        _bad(types.camera, text, "finite values")


def test_view_quantizer_follows_the_dct_codec():
    from viewer.codec.registry import accepted_quantizers, get_codec

    assert types.view_quantizers() == accepted_quantizers(get_codec("dct")) == ("affine8", "thesis", "float16")
    for name in types.view_quantizers():
        assert types.view_quantizer(name) == name
    _bad(types.view_quantizer, "jpeg", "unknown quantizer 'jpeg': use one of affine8, thesis, float16")
    _bad(types.view_quantizer, "uint8", "take no quantizer 'uint8'")


def _subparser(name):
    return build_parser()._subparsers._group_actions[0].choices[name]


def _help(name, flag):
    action = next(a for a in _subparser(name)._actions if flag in a.option_strings)
    return " ".join(action.help.split())


def test_codec_help_lists_the_whole_registry():
    from viewer.codec.registry import CODECS, DEFAULT_CODEC, accepted_quantizers

    codec_help, quant_help = _help("encode", "--codec"), _help("encode", "--quant")
    assert all(name in codec_help for name in CODECS) and f"default: {DEFAULT_CODEC}" in codec_help
    for codec in CODECS.values():
        assert codec.name in quant_help and ", ".join(accepted_quantizers(codec)) in quant_help
    assert "dct: affine8, thesis, float16" in quant_help and "nearest, lerp: uint8" in quant_help
    for command in ("view", "shot", "bench"):
        assert "affine8, thesis, float16" in _help(command, "--quant")


def test_a_new_codec_shows_in_the_help(monkeypatch):
    from viewer.codec import registry
    from viewer.codec.codecs.lerp import LerpCodec

    class Halfway(LerpCodec):  # a throwaway codec: lerp under another name
        name = "halfway"

    monkeypatch.setattr(registry, "CODECS", dict(registry.CODECS))
    registry.register(Halfway())
    assert "halfway" in _help("encode", "--codec")
    assert "nearest, lerp, halfway: uint8" in _help("encode", "--quant")


def test_scene_help_follows_the_scene_registries(monkeypatch):
    import viewer.scene as scene_pkg
    from viewer.scene import BUILTIN_SCENES, SCENE_FORMATS, UP_CHOICES
    from viewer.scene.format import SceneFormat

    for command in ("view", "shot", "bake", "quality", "bench", "bench-bake", "bench-scene"):
        text = _help(command, "--scene")
        assert all(name in text for name in BUILTIN_SCENES), command
        assert all(e in text for f in SCENE_FORMATS.values() for e in f.extensions), command
        up = next(a for a in _subparser(command)._actions if "--up" in a.option_strings)
        assert tuple(up.choices) == UP_CHOICES and "glTF 2.0: y" in up.help
    monkeypatch.setattr(scene_pkg, "SCENE_FORMATS", dict(SCENE_FORMATS))
    scene_pkg.register_format(SceneFormat("stl", "STL", (".stl",), up="z", load=lambda path, up: None))
    assert "STL (.stl)" in _help("bake", "--scene") and "OBJ, PLY, STL: z" in _help("bake", "--up")


def test_the_headless_main_job_needs_no_window_system(small_bake_path, tmp_path):
    """Without a display, the main job (with its frame log) runs with glfw unimportable."""
    log = tmp_path / "frames.csv"
    code = ("import sys; sys.modules['glfw'] = None; from viewer.cli import main; "
            f"sys.exit(main(['--bake-file', {str(small_bake_path)!r}, '--mode', 'lerp', '--phase', '0.4', "
            f"'--frames', '2', '--size', '32x18', '--quiet', '--log-frames', {str(log)!r}, "
            f"'--out', {str(tmp_path / 'sheet.png')!r}]))")
    env = {"DISPLAY": "", "WAYLAND_DISPLAY": "", "DYNLIGHT_CACHE_DIR": str(tmp_path / "cache")}
    import os

    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300,
                          env={**os.environ, **env})
    assert proc.returncode == 0, proc.stderr
    assert len(log.read_text().splitlines()) == 3 and (tmp_path / "sheet.png").exists()
