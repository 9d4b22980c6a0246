"""The command line end to end on small inputs."""

import json

import numpy as np
from PIL import Image

from tests.conftest import run_cli
from viewer.assets import read_bake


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
    for mode in ("nearest", "lerp", "cpu-idct", "gpu-idct/fast", "gpu-idct/thesis", "shadowmap", "difference"):
        assert any(line.startswith(mode + " ") for line in first.stdout.splitlines()), mode  # frame-time table
    image = np.asarray(Image.open(sheet))
    assert image.shape == (7 * (270 + 18), 4 * 480, 3) and image.std() > 10
    second = run_cli("view", *args, env=env)
    assert second.returncode == 0 and "using cached" in second.stdout and "encode:" not in second.stdout
    names = sorted(p.name for p in (tmp_path / "cache").iterdir())
    assert len(names) == 3 and names[0].endswith("-k4-affine8-blur5.npz") and names[1].endswith("-k4-affine8-none.npz")


def test_view_headless_frames_and_log(tmp_path):
    log = tmp_path / "frames.csv"
    proc = run_cli("view", "--window", "headless", "--frames", "3", "--resolution", "32", "--samples", "4",
                   "--sky-rays", "4", "--quiet", "--mode", "shadowmap", "--log-frames", log,
                   env={"DYNLIGHT_CACHE_DIR": str(tmp_path / "cache")})
    assert proc.returncode == 0, proc.stderr
    assert "mode: shadowmap" in proc.stdout
    lines = log.read_text().splitlines()
    assert lines[0].startswith("frame,mode,phase,gpu_upload_ms") and len(lines) == 4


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
    assert 0 < report["throughput_ratio"] <= 1.0
    assert "embreex raw rays/s" in proc.stdout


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
