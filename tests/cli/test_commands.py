"""The command line end to end on small inputs."""

import json

import numpy as np
import pytest
from PIL import Image

from tests.conftest import run_cli
from viewer.bake.bakefile import read_bake


def test_bake_exports_pngs_and_stats(tmp_path):
    out, pngs, stats = tmp_path / "b.npz", tmp_path / "png", tmp_path / "stats.json"
    proc = run_cli("bake", "--scene", "five-cubes", "--resolution", "32", "--samples", "4", "--quiet",
                   "--out", out, "--export-dir", pngs, "--stats", stats)
    assert proc.returncode == 0, proc.stderr
    meta, arrays = read_bake(out)
    assert meta["scene"] == "five-cubes"
    files = sorted(pngs.glob("sample_*.png"))
    assert [f.name for f in files] == [f"sample_{i:03d}.png" for i in range(4)]
    assert np.array_equal(np.asarray(Image.open(files[2])), arrays["samples"][2])
    numbers = json.loads(stats.read_text())
    assert numbers["sun_rays"] > 0 and numbers["total_s"] > 0


def test_main_job_without_a_display_renders_every_mode_headless(tmp_path):
    env = {"DYNLIGHT_CACHE_DIR": str(tmp_path / "cache"), "DISPLAY": "", "WAYLAND_DISPLAY": ""}
    sheet = tmp_path / "sheet.png"
    args = ["--resolution", "32", "--samples", "4", "--sky-rays", "4", "--quiet", "--out", sheet]
    first = run_cli(*args, env=env)
    assert first.returncode == 0, first.stderr
    assert "no display found; rendering headless" in first.stdout
    assert "first use" in first.stdout and "encode: K = 4" in first.stdout
    rows = ("nearest", "lerp", "cpu-idct", "gpu-idct/fast", "gpu-idct/thesis", "shadowmap", "difference", "sunvis", "pca")
    for mode in rows:
        assert any(line.startswith(mode + " ") for line in first.stdout.splitlines()), mode  # frame-time table
    image = np.asarray(Image.open(sheet))
    assert image.shape == (len(rows) * (270 + 18), 4 * 480, 3) and image.std() > 10
    second = run_cli("view", *args, env=env)
    assert second.returncode == 0 and "using cached" in second.stdout and "encode:" not in second.stdout
    names = sorted(p.name for p in (tmp_path / "cache").iterdir())
    assert len(names) == 5 and names[0].endswith("-dct-v1-k4-affine8-blur5.npz")
    assert names[1].endswith("-dct-v1-k4-affine8-none.npz") and names[2].endswith("-pca-v1-k4-t32.npz")
    assert names[3].endswith("-sunvis-v2-k4-t64.npz")


def test_view_headless_frames_and_log(tmp_path):
    log = tmp_path / "frames.csv"
    proc = run_cli("view", "--window", "headless", "--frames", "3", "--resolution", "32", "--samples", "4",
                   "--sky-rays", "4", "--quiet", "--mode", "shadowmap", "--log-frames", log,
                   env={"DYNLIGHT_CACHE_DIR": str(tmp_path / "cache")})
    assert proc.returncode == 0, proc.stderr
    assert "mode: shadowmap" in proc.stdout
    lines = log.read_text().splitlines()
    assert lines[0].startswith("frame,mode,phase,gpu_upload_ms") and len(lines) == 4
    assert lines[0].endswith(",sigmoid") and all(line.endswith(",monotone") for line in lines[1:])


def test_shot_and_its_bad_input(tmp_path):
    env = {"DYNLIGHT_CACHE_DIR": str(tmp_path / "cache")}
    common = ["--resolution", "32", "--samples", "4", "--sky-rays", "4", "--quiet"]
    out = tmp_path / "shot.png"
    proc = run_cli("shot", "--mode", "gpu-idct/thesis", "--phase", "0.3", "--size", "64x48", "--out", out,
                   *common, env=env)
    assert proc.returncode == 0, proc.stderr
    assert np.asarray(Image.open(out)).shape == (48, 64, 3)
    for args, text in ((["--mode", "raytrace"], "unknown mode"), (["--size", "big"], "--size"),
                       (["--phase", "1.5"], "--phase"), (["--camera", "1,2"], "--camera"),
                       (["--quant", "jpeg"], "quantizer")):
        bad = run_cli("shot", *args, "--out", tmp_path / "bad.png", *common, env=env)
        lines = bad.stderr.strip().splitlines()
        assert bad.returncode == 2 and len(lines) == 1 and text in lines[0], bad.stderr
    assert not (tmp_path / "bad.png").exists()


def test_view_glfw_without_a_display_is_a_clear_error(tmp_path):
    proc = run_cli("view", "--window", "glfw", env={"DISPLAY": "", "WAYLAND_DISPLAY": ""})
    assert proc.returncode == 2 and "no display" in proc.stderr


def test_bench_bake_reports_throughput(tmp_path):
    out = tmp_path / "bench.json"
    proc = run_cli("bench-bake", "--resolution", "64", "--samples", "8", "--quiet", "--json", out)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(out.read_text())
    assert report["rays"]["total"] == report["rays"]["sun"] + report["rays"]["sky"] > 0
    # the bake's rays/s against a separate calibration run's: near 1 on a quiet machine, but two timings
    # (the goal is the benchmark's to judge, not a test's); here only that it is measured and finite
    assert 0 < report["throughput_ratio"] < 10
    assert "embreex raw rays/s" in proc.stdout
    gather = report["gather"]  # the default bake has bounce light: its gather's own ratio
    assert gather["rays"] > 0 and 0 < gather["throughput_ratio"] <= 1.0 and gather["warm_s"] >= 0
    assert abs(gather["throughput_ratio"] - gather["rays_per_s"] / gather["inside_run_rays_per_s"]) < 1e-9


def test_help_and_version():
    assert run_cli("--version").stdout.startswith("dynlight ")
    assert "bake" in run_cli("--help").stdout


def test_view_with_an_unusable_display_is_one_line(tmp_path):
    proc = run_cli("view", "--window", "glfw", "--resolution", "32", "--samples", "4", "--sky-rays", "4", "--quiet",
                   env={"DISPLAY": ":987", "DYNLIGHT_CACHE_DIR": str(tmp_path)})
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and "cannot open an OpenGL 3.3 core window" in lines[0], proc.stderr


def test_shot_from_a_bake_file(small_bake_path, tmp_path):
    out = tmp_path / "shot.png"
    proc = run_cli("shot", "--bake-file", small_bake_path, "--mode", "cpu-idct", "--size", "64x36", "--quiet",
                   "--out", out, env={"DYNLIGHT_CACHE_DIR": str(tmp_path / "cache")})
    assert proc.returncode == 0, proc.stderr
    assert np.asarray(Image.open(out)).shape == (36, 64, 3)
    wrong = run_cli("shot", "--bake-file", small_bake_path, "--scene", "five-cubes", "--out", out, "--quiet",
                    env={"DYNLIGHT_CACHE_DIR": str(tmp_path / "cache")})
    assert wrong.returncode == 2 and "baked from 'thesis-room'" in wrong.stderr


def test_unwritable_outputs_are_refused_before_any_work(small_bake_path, tmp_path):
    folder = tmp_path / "a-folder.npz"
    folder.mkdir()
    (tmp_path / "d.png").write_text("a file, not a folder")
    small = ["--resolution", "16", "--samples", "2", "--quiet"]
    for args in (["encode", small_bake_path, "--out", folder, "--quiet"],
                 ["expand", small_bake_path, "--phase", "0.1", "--out", tmp_path / "d.png" / "x.png"],
                 ["bake", *small, "--out", tmp_path / "b.npz", "--stats", tmp_path],
                 ["view", "--window", "headless", "--speed", "nan", *small],
                 ["shot", "--camera", "0,30,-1", "--out", tmp_path / "s.png", *small]):
        proc = run_cli(*args, env={"DYNLIGHT_CACHE_DIR": str(tmp_path / "cache")})
        lines = proc.stderr.strip().splitlines()
        assert proc.returncode == 2 and len(lines) == 1 and lines[0].startswith("dynlight: error:"), (args, proc.stderr)
    assert not (tmp_path / "b.npz").exists() and not (tmp_path / "s.png").exists()


def test_an_interrupted_view_leaves_no_frame_log(tmp_path, monkeypatch, view_data):
    import viewer.app as app

    log = tmp_path / "frames.csv"
    options = app.ViewOptions(data=view_data, mode="lerp", frames=50, log_frames=log)

    def interrupted(config):
        config.on_render(0.0, 1 / 60)
        raise KeyboardInterrupt

    monkeypatch.setattr(app.mglw, "run_window_config_instance", interrupted)
    try:
        app.run(options, ["--window", "headless", "--backend", "egl", "--size", "64x36"])
    except KeyboardInterrupt:
        pass
    assert sorted(p.name for p in tmp_path.iterdir()) == []


NO_DISPLAY = {"DISPLAY": "", "WAYLAND_DISPLAY": ""}
TINY = ["--resolution", "32", "--samples", "4", "--sky-rays", "4", "--quiet"]


def _log_rows(path):
    import csv

    return list(csv.DictReader(open(path)))


def test_the_no_display_fallback_honours_every_view_flag(tmp_path):
    env = {**NO_DISPLAY, "DYNLIGHT_CACHE_DIR": str(tmp_path / "cache")}
    sheet, log = tmp_path / "sheet.png", tmp_path / "frames.csv"
    proc = run_cli("view", "--mode", "cpu-idct", "--phase", "0.5", "--frames", "3", "--log-frames", log,
                   "--size", "64x36", "--speed", "2", "--no-blur", "--sigmoid", "thesis", "--light-only", "--no-hud",
                   "--out", sheet, *TINY, env=env, cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert "no display found; rendering headless" in proc.stdout
    # --mode and --phase: that mode's row alone, at that phase alone
    tile = np.asarray(Image.open(sheet))
    assert tile.shape == (270 + 18, 480, 3)
    # --frames, --size, --log-frames, --speed: three timed frames at 64x36, each a row of the log
    table = [line.split() for line in proc.stdout.splitlines() if line.startswith("cpu-idct ")]
    assert len(table) == 1 and table[0][-1] == "3" and "at 64x36" in proc.stdout
    rows = _log_rows(log)
    assert [r["frame"] for r in rows] == ["0", "1", "2"] and {r["mode"] for r in rows} == {"cpu-idct"}
    assert [float(r["phase"]) for r in rows] == pytest.approx([0.5 + (i + 1) * 2 / 60 / 64 for i in range(3)], abs=1e-6)
    assert {r["sigmoid"] for r in rows} == {"thesis"} and all(float(r["wall_ms"]) > 0 for r in rows)
    # --no-blur, --sigmoid thesis, --light-only: the tile is the shot with the same flags
    shot = tmp_path / "shot.png"
    proc = run_cli("shot", "--mode", "cpu-idct", "--phase", "0.5", "--size", "480x270", "--no-blur", "--sigmoid",
                   "thesis", "--light-only", "--out", shot, *TINY, env=env)
    assert proc.returncode == 0, proc.stderr
    assert np.abs(tile[18:].astype(int) - np.asarray(Image.open(shot)).astype(int)).max() <= 1
    # the defaults (blur, monotone sigmoid, albedo), --paused: another picture, a still sun
    sheet2, log2 = tmp_path / "sheet2.png", tmp_path / "frames2.csv"
    proc = run_cli("view", "--mode", "cpu-idct", "--phase", "0.5", "--paused", "--frames", "2", "--log-frames",
                   log2, "--out", sheet2, *TINY, env=env)
    assert proc.returncode == 0, proc.stderr
    assert np.abs(np.asarray(Image.open(sheet2))[18:].astype(int) - tile[18:].astype(int)).mean() > 5
    rows = _log_rows(log2)
    assert [r["phase"] for r in rows] == ["0.500000"] * 2 and {r["sigmoid"] for r in rows} == {"monotone"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cache", "frames.csv", "frames2.csv", "sheet.png",
                                                          "sheet2.png", "shot.png"]  # no temp file left


def test_view_passes_light_only_and_the_sigmoid_to_the_window(monkeypatch, small_bake_path, tmp_path, capsys):
    import viewer.app
    from viewer import cli

    got = []
    monkeypatch.setattr(viewer.app, "run", lambda options, window_args: got.append(options))
    monkeypatch.setenv("DYNLIGHT_CACHE_DIR", str(tmp_path / "cache"))
    common = ["view", "--window", "headless", "--bake-file", str(small_bake_path), "--quiet"]
    assert cli.main([*common, "--light-only", "--sigmoid", "thesis"]) == 0
    assert cli.main([*common, "--no-sigmoid"]) == 0
    assert cli.main(common) == 0
    assert [(o.light_only, o.sigmoid) for o in got] == [(True, "thesis"), (False, "off"), (False, "monotone")]


def test_shot_sigmoid_curves(tmp_path):
    env = {"DYNLIGHT_CACHE_DIR": str(tmp_path / "cache")}
    images = {}
    for name, flags in (("monotone", []), ("thesis", ["--sigmoid", "thesis"]), ("off", ["--sigmoid", "off"]),
                        ("no-sigmoid", ["--no-sigmoid"])):
        out = tmp_path / f"{name}.png"
        proc = run_cli("shot", "--mode", "gpu-idct/fast", "--phase", "0.5", "--size", "96x54", *flags, "--out", out,
                       *TINY, env=env)
        assert proc.returncode == 0, proc.stderr
        images[name] = np.asarray(Image.open(out)).astype(int)
    assert np.array_equal(images["off"], images["no-sigmoid"])  # --no-sigmoid is --sigmoid off
    # at noon the thesis's curve crushes the dark range to black: darker than the monotone one
    assert images["thesis"].min() <= images["monotone"].min() and \
        np.abs(images["thesis"] - images["monotone"]).max() > 5
    assert np.abs(images["monotone"] - images["off"]).max() > 5
    both = run_cli("shot", "--sigmoid", "thesis", "--no-sigmoid", "--out", tmp_path / "x.png", *TINY, env=env)
    lines = both.stderr.strip().splitlines()
    assert both.returncode == 2 and len(lines) == 1 and "not allowed with" in lines[0]


def test_shot_and_view_start_in_sunvis_or_say_why_not(small_bake_path, tmp_path):
    """Without --mode: sunvis where the bake has its transitions; a bake without them (made
    elsewhere, or --no-sun-transitions) starts in gpu-idct and says so in one line."""
    env = {"DYNLIGHT_CACHE_DIR": str(tmp_path / "cache")}
    out = tmp_path / "s.png"
    proc = run_cli("shot", "--bake-file", small_bake_path, "--size", "64x36", "--quiet", "--out", out, env=env)
    assert proc.returncode == 0, proc.stderr
    assert "(sunvis," in proc.stdout and "no sun-visibility" not in proc.stdout, proc.stdout
    bare = tmp_path / "bare.npz"
    assert run_cli("bake", *TINY, "--bounces", "0", "--no-sun-transitions", "--out", bare).returncode == 0
    proc = run_cli("shot", "--bake-file", bare, "--size", "64x36", "--quiet", "--out", out, env=env)
    assert proc.returncode == 0, proc.stderr
    note = [line for line in proc.stdout.splitlines() if "no sun-visibility transitions" in line]
    assert len(note) == 1 and "gpu-idct" in note[0] and "(gpu-idct/fast," in proc.stdout, proc.stdout
    proc = run_cli("view", "--bake-file", bare, "--window", "headless", "--frames", "2", "--size", "64x36",
                   "--quiet", env=env)
    assert proc.returncode == 0, proc.stderr
    assert "starting in gpu-idct" in proc.stdout and "mode: gpu-idct/fast" in proc.stdout, proc.stdout


# --- defects of the command line: each test fails on the code before its fix -------------------------

def _parse(*argv):
    from viewer.cli import build_parser

    return vars(build_parser().parse_args([str(a) for a in argv]))


def test_a_negative_value_after_a_space_is_the_option_s_value():
    """``--camera -120,40,12`` is the same as ``--camera=-120,40,12`` (argparse alone takes a value
    that starts with '-' for an option unless it is a plain negative number)."""
    for flag, value in (("--camera", "-120,40,12"), ("--camera", "-1.5,-30,4,-2,0,1"), ("--yaw-deg", "-1e-3"),
                        ("--phase", "-.25e-1")):
        spaced = ["shot", "--out", "s.png", flag, value]
        if flag == "--phase":  # a bad phase: the same one-line error either way (not "expected one argument")
            with pytest.raises(SystemExit) as exc:
                _parse(*spaced)
            assert exc.value.code == 2
            continue
        assert _parse(*spaced) == _parse("shot", "--out", "s.png", f"{flag}={value}"), (flag, value)
    args = _parse("shot", "--out", "s.png", "--camera", "-120,40,12")
    assert [float(v) for v in args["camera"]] == [-120.0, 40.0, 12.0]
    assert _parse("shot", "--out", "s.png", "--cam", "-120,40,12") == args  # an abbreviation, as argparse allows
    assert _parse("view", "--yaw", "-1e-3")["yaw_deg"] == -0.001


def test_shot_with_a_camera_after_a_space(small_bake_path, tmp_path):
    env = {"DYNLIGHT_CACHE_DIR": str(tmp_path / "cache")}
    common = ["shot", "--bake-file", small_bake_path, "--mode", "lerp", "--size", "64x36", "--quiet"]
    spaced, joined = tmp_path / "spaced.png", tmp_path / "joined.png"
    proc = run_cli(*common, "--camera", "-120,40,12", "--out", spaced, env=env)
    assert proc.returncode == 0, proc.stderr
    assert run_cli(*common, "--camera=-120,40,12", "--out", joined, env=env).returncode == 0
    assert np.array_equal(np.asarray(Image.open(spaced)), np.asarray(Image.open(joined)))
    other = tmp_path / "other.png"
    assert run_cli(*common, "--camera", "60,40,12", "--out", other, env=env).returncode == 0
    assert not np.array_equal(np.asarray(Image.open(spaced)), np.asarray(Image.open(other)))  # the camera applies


@pytest.mark.parametrize("args, flag", [(["--phase", "1.5"], "--phase"), (["--bounces", "99"], "--bounces"),
                                        (["--size", "big"], "--size"), (["--mode", "raytrace"], "unknown mode"),
                                        (["--quant", "jpeg"], "quantizer"),
                                        (["--samples", "16", "--coeffs", "17"], "--coeffs")])
def test_view_checks_its_arguments_before_anything_else(tmp_path, args, flag):
    """Without a display the main job falls back to headless rendering and says so; a bad argument
    is refused first, alone: one line on stderr, nothing on stdout, nothing baked."""
    proc = run_cli("view", *args, "--quiet", env={"DISPLAY": "", "WAYLAND_DISPLAY": "",
                                                  "DYNLIGHT_CACHE_DIR": str(tmp_path / "cache")})
    lines = proc.stderr.strip().splitlines()
    assert proc.returncode == 2 and len(lines) == 1 and flag in lines[0], proc.stderr
    assert proc.stdout == "" and not (tmp_path / "cache").exists(), proc.stdout


def test_shot_releases_the_renderer_when_drawing_fails(small_bake_path, tmp_path, monkeypatch):
    import viewer.headless
    from viewer.cli import main
    from viewer.render.renderer import Renderer

    monkeypatch.setenv("DYNLIGHT_CACHE_DIR", str(tmp_path / "cache"))
    released = []
    real_release = Renderer.release
    monkeypatch.setattr(Renderer, "release", lambda self: (released.append(self), real_release(self)))

    def broken(*args, **kwargs):
        raise RuntimeError("the driver gave up")

    common = ["shot", "--bake-file", str(small_bake_path), "--mode", "lerp", "--size", "32x18", "--quiet"]
    for name, extra in (("render_image", []), ("phase_strip", ["--phases", "0.2,0.4"])):
        monkeypatch.setattr(viewer.headless, name, broken)
        released.clear()
        with pytest.raises(RuntimeError, match="gave up"):
            main([*common, *extra, "--out", str(tmp_path / "s.png")])
        assert len(released) == 1, name
        assert not (tmp_path / "s.png").exists()
        monkeypatch.undo()
        monkeypatch.setenv("DYNLIGHT_CACHE_DIR", str(tmp_path / "cache"))
        monkeypatch.setattr(Renderer, "release", lambda self: (released.append(self), real_release(self)))
    released.clear()
    assert main([*common, "--out", str(tmp_path / "s.png")]) == 0 and len(released) == 1  # and on success


def test_encode_reports_the_size_of_the_file_it_wrote(small_bake_path, tmp_path):
    from viewer.budget import format_bytes

    out = tmp_path / "coded.npz"
    proc = run_cli("encode", small_bake_path, "--coeffs", "8", "--quiet", "--out", out)
    assert proc.returncode == 0, proc.stderr
    on_disk = out.stat().st_size
    line = proc.stdout.strip().splitlines()[-1]
    assert f"{format_bytes(on_disk)} on disk" in line, line
    # the in-memory figure, where given, is named as such (and is not the file's size)
    assert "MiB stored" not in line and "stored vs" not in line, line


def test_bake_options_with_a_bake_file_are_named_as_ignored(small_bake_path, tmp_path, monkeypatch, capsys):
    """With --bake-file the file's bake applies: a bake option given with it changes nothing, and
    one line on stderr says which were ignored; none given, no line."""
    import viewer.app
    from viewer.cli import build_parser, main

    got = []
    monkeypatch.setattr(viewer.app, "run", lambda options, window_args: got.append(options))
    monkeypatch.setenv("DYNLIGHT_CACHE_DIR", str(tmp_path / "cache"))
    common = ["view", "--window", "headless", "--bake-file", str(small_bake_path), "--quiet"]
    assert main(common) == 0
    assert "ignor" not in capsys.readouterr().err
    assert main([*common, "--emission-scale", "3", "--resolution", "64", "--no-sun-transitions",
                 "--lightmap-scale", "floor*=2"]) == 0
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and "--bake-file" in lines[0], lines
    for flag in ("--emission-scale", "--resolution", "--no-sun-transitions", "--lightmap-scale"):
        assert flag in lines[0], (flag, lines[0])
    assert "--samples" not in lines[0]  # not given: not named
    assert got[0].data.bake_meta == got[1].data.bake_meta  # the same bake either way
    # a bad value of an ignored option is not an error (it is ignored), a malformed one still is
    assert main([*common, "--bounces", "99"]) == 0
    assert "--bounces" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([*common, "--bounces", "many"])
    shot = next(a for a in build_parser()._subparsers._group_actions[0].choices["shot"]._actions
                if "--bake-file" in a.option_strings)
    assert "ignored" in shot.help  # the help says so too
