"""A smoke run of `dynlight bench --quick`: the shape of its output (no timed assertions)."""

import csv
import json

import numpy as np

from tests.conftest import run_cli


def test_bench_quick_writes_every_output(tmp_path):
    out = {k: tmp_path / f"b.{k}" for k in ("json", "csv", "md")}
    proc = run_cli("bench", "--quick", "--resolution", "32", "--samples", "16", "--sky-rays", "4", "--quiet",
                   "--json", out["json"], "--csv", out["csv"], "--plots", tmp_path / "plots", "--report", out["md"],
                   env={"DYNLIGHT_CACHE_DIR": str(tmp_path / "cache")}, timeout=600)
    assert proc.returncode == 0, proc.stderr
    report = json.loads(out["json"].read_text())
    assert report["renderer"] and report["size"] == [320, 180]
    assert set(report["modes"]) == {"nearest", "lerp", "cpu-idct", "gpu-idct/fast", "gpu-idct/thesis", "shadowmap"}
    for mode, m in report["modes"].items():
        assert m["wall_ms_median"] > 0 and m["gpu_ms_median"] >= 0 and m["frames"] >= 1, mode
        assert "scene" in m["passes"]
    assert "shadow" in report["modes"]["shadowmap"]["passes"]
    assert report["software_rasterizer"] == ("llvmpipe" in report["renderer"].lower())
    if report["software_rasterizer"]:
        assert "meaningless" in report["warning"]
    for mode in report["polygons"]:
        assert [p["triangles"] for p in report["polygons"][mode]] == [32, 32 * 9]
    assert len(report["dolly"]["lerp"]) == 2
    t = report["targets"]
    assert {"fastest_dynamic_vs_lerp", "thesis_vs_fast_gpu_idct", "cpu_rebuild_vs_read", "polygon_growth"} <= set(t)
    assert report["memory"]["gpu_bytes"]["lerp"]["samples"] == 16 * report["memory"]["disk_bytes"][
        "raw samples (N x H x W x 3 uint8)"] // 16
    assert "geometry" in report["polygons"] and "geometry" not in report["modes"]
    above = t["polygon_light_cost_above_geometry"]
    for m in ("lerp", "cpu-idct", "gpu-idct/fast"):  # the frame minus the geometry reference, as reported
        first, last = report["polygons"][m][0]["wall_ms_median"], report["polygons"][m][-1]["wall_ms_median"]
        geo = report["polygons"]["geometry"]
        assert abs(above[m]["largest_ms"] - (last - geo[-1]["wall_ms_median"])) < 1e-9
        assert abs(above[m]["smallest_ms"] - (first - geo[0]["wall_ms_median"])) < 1e-9
    assert set(t["polygon_growth_floor_from_geometry"]) == {"cpu-idct", "gpu-idct/fast"}
    rows = list(csv.DictReader(open(out["csv"])))
    assert {r["section"] for r in rows} == {"fullscreen", "dolly", "polygons"}
    # half the frames of a run are timed whole (no per-pass drains), the others per pass
    full = [r for r in rows if r["section"] == "fullscreen" and r["mode"] == "lerp"]
    whole = [r for r in full if r["instrumented"] == "False"]
    assert whole and all(r["wall_scene_ms"] == "" for r in whole)
    assert all(float(r["wall_scene_ms"]) > 0 for r in full if r["instrumented"] == "True")
    assert report["modes"]["lerp"]["frames_timed_whole"] == len(whole)
    walls = sorted(float(r["wall_ms"]) for r in whole)  # the frame statistics come from those frames alone
    assert abs(report["modes"]["lerp"]["wall_ms_median"] - float(np.median(walls))) < 1e-3
    for mode, m in report["modes"].items():
        assert m["frames_timed_whole"] + m["frames_instrumented"] == m["frames"], mode
        assert m["passes"]["scene"]["frames_with_pass"] == m["frames_instrumented"], mode
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == ["bench-dolly.png", "bench-passes.png",
                                                                   "bench-polygons.png"]
    assert "## Targets" in out["md"].read_text()
    assert "fastest dynamic" in proc.stdout
