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


def test_main_job_bakes_once_then_uses_the_cache(tmp_path):
    env = {"DYNLIGHT_CACHE_DIR": str(tmp_path / "cache")}
    sheet = tmp_path / "sheet.png"
    args = ["--resolution", "32", "--samples", "4", "--sky-rays", "4", "--quiet", "--out", sheet]
    first = run_cli(*args, env=env)
    assert first.returncode == 0, first.stderr
    assert "first use" in first.stdout
    image = np.asarray(Image.open(sheet))
    assert image.ndim == 3 and image.std() > 10  # not blank
    second = run_cli("view", *args, env=env)
    assert second.returncode == 0 and "using cached" in second.stdout
    assert len(list((tmp_path / "cache").iterdir())) == 1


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
