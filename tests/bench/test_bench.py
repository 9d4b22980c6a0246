"""A smoke run of `dynlight bench --quick`: the shape of its output (no timed assertions); the
targets table, the resident-memory reading and the report's prose on numbers made by hand."""

import csv
import json
import re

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
    assert set(report["modes"]) == {"nearest", "lerp", "cpu-idct", "gpu-idct/fast", "gpu-idct/thesis", "shadowmap", "sunvis", "pca"}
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
    assert set(t) == {"fastest_dynamic_vs_lerp", "sunvis_vs_lerp", "thesis_vs_fast_gpu_idct", "cpu_rebuild_vs_read",
                      "polygon_growth/cpu-idct", "polygon_growth/gpu-idct/fast"}
    # 16 samples of the 32x32 lightmap, 3 bytes a texel: 16 * 32 * 32 * 3 bytes, by hand
    assert report["settings"]["lightmap"] == [32, 32]
    assert report["memory"]["gpu_bytes"]["lerp"]["samples"] == 49152
    assert report["memory"]["disk_bytes"]["raw samples (N x H x W x 3 uint8)"] == 49152
    # resident memory after each mode's first run, in the order they ran: a real process's size
    resident = report["memory"]["resident_bytes"]
    assert list(resident) == ["before any mode", *report["modes"]]
    assert all(20 * 2**20 < v <= report["memory"]["resident_peak_bytes"] for v in resident.values()), resident
    assert "geometry" in report["polygons"] and "geometry" not in report["modes"]
    a = report["polygon_analysis"]
    assert set(a["growth_floor_from_geometry"]) == {"cpu-idct", "gpu-idct/fast"}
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

    def polygon_median(mode, triangles):  # from the CSV's frames, not from the report
        return float(np.median([float(r["wall_ms"]) for r in rows if r["section"] == "polygons" and r["mode"] == mode
                                and r["triangles"] == str(triangles) and r["instrumented"] == "False"]))

    for m in ("lerp", "cpu-idct", "gpu-idct/fast"):  # the light's own cost: its frames less the mesh's alone
        for i, (key, triangles) in enumerate((("smallest_ms", 32), ("largest_ms", 288))):
            assert abs(a["light_cost_above_geometry"][m][key]
                       - (polygon_median(m, triangles) - polygon_median("geometry", triangles))) < 1e-3, (m, key)
    for mode, m in report["modes"].items():
        assert m["frames_timed_whole"] + m["frames_instrumented"] == m["frames"], mode
        assert m["passes"]["scene"]["frames_with_pass"] == m["frames_instrumented"], mode
    assert sorted(p.name for p in (tmp_path / "plots").iterdir()) == ["bench-dolly.png", "bench-passes.png",
                                                                   "bench-polygons.png"]
    md = out["md"].read_text()
    assert "## Targets" in md and "resident after its first run" in md
    assert "fastest dynamic" in proc.stdout


def fake_report(lerp_mean=10.0, cpu_mean=12.0, fast_mean=14.0, thesis_median=700.0, rebuild_ms=3.0, read_ms=2.0,
                sunvis_mean=12.5):
    """A report with numbers made by hand, as run_bench would lay them out."""
    from viewer.bench import BENCH_MODES

    modes = {m: {"wall_ms_mean": 20.0, "wall_ms_median": 20.0, "passes": {}} for m in BENCH_MODES}
    modes["lerp"].update(wall_ms_mean=lerp_mean, wall_ms_median=lerp_mean)
    modes["cpu-idct"].update(wall_ms_mean=cpu_mean, wall_ms_median=cpu_mean)
    modes["gpu-idct/fast"].update(wall_ms_mean=fast_mean, wall_ms_median=fast_mean)
    modes["gpu-idct/thesis"].update(wall_ms_median=thesis_median)
    modes["sunvis"].update(wall_ms_mean=sunvis_mean, wall_ms_median=sunvis_mean)
    sizes = (1000, 1000000)
    polygons = {m: [{"triangles": n, "wall_ms_median": ms} for n, ms in zip(sizes, (10.0, 10.5))]
                for m in ("geometry",) + BENCH_MODES}
    polygons["geometry"] = [{"triangles": n, "wall_ms_median": ms} for n, ms in zip(sizes, (2.0, 4.0))]
    polygons["cpu-idct"] = [{"triangles": n, "wall_ms_median": ms} for n, ms in zip(sizes, (12.0, 15.0))]
    return {"modes": modes, "polygons": polygons, "software_rasterizer": True,
            "cpu_rebuild": {"rebuild_ms": rebuild_ms, "read_ms": read_ms, "bytes": 3 * 2**20},
            "settings": {"K": 32, "N": 128, "lightmap": [1024, 1024], "cycle_s": 64.0, "keyframes_per_sample": 1}}


def test_targets_table_on_numbers_made_by_hand():
    from viewer.bench.targets import evaluate, polygon_analysis

    t = evaluate(fake_report())
    assert t["fastest_dynamic_vs_lerp"]["mode"] == "cpu-idct"
    assert t["fastest_dynamic_vs_lerp"]["ratio"] == 1.2 and t["fastest_dynamic_vs_lerp"]["met"]  # 12 / 10 <= 1.25
    assert not evaluate(fake_report(cpu_mean=13.0))["fastest_dynamic_vs_lerp"]["met"]  # 1.3
    assert t["sunvis_vs_lerp"]["ratio"] == 1.25 and t["sunvis_vs_lerp"]["met"]  # 12.5 / 10
    assert not evaluate(fake_report(sunvis_mean=12.6))["sunvis_vs_lerp"]["met"]
    assert t["thesis_vs_fast_gpu_idct"]["ratio"] == 50.0 and t["thesis_vs_fast_gpu_idct"]["met"]  # 700 / 14
    assert t["thesis_vs_fast_gpu_idct"]["measured"] == "50x"
    assert not evaluate(fake_report(thesis_median=690.0))["thesis_vs_fast_gpu_idct"]["met"]
    assert t["cpu_rebuild_vs_read"]["ratio"] == 1.5 and t["cpu_rebuild_vs_read"]["met"]  # 3 / 2
    assert "3 MiB (3.0 / 2.0 ms)" in t["cpu_rebuild_vs_read"]["label"]
    assert t["polygon_growth/cpu-idct"]["ratio"] == 1.25 and not t["polygon_growth/cpu-idct"]["met"]  # 15 / 12
    assert t["polygon_growth/gpu-idct/fast"]["ratio"] == 1.05 and t["polygon_growth/gpu-idct/fast"]["met"]
    a = polygon_analysis(fake_report()["polygons"])
    assert a["light_cost_above_geometry"]["cpu-idct"] == {"smallest_ms": 10.0, "largest_ms": 11.0, "growth": 1.1}
    assert a["growth_floor_from_geometry"]["cpu-idct"] == (12.0 + 2.0) / 12.0
    assert a["growth_geometry"] == 2.0
    assert a["shadowmap_slower_than_dynamic_from_triangles"] is None  # 10.5 < 15 and 10.5 at the top


def test_the_report_prose_has_no_figures_of_its_own():
    """Every figure in "Where the time goes" comes from the run: the history bullets have none, and
    the others change with the numbers they describe."""
    from viewer.bench.report import bounds_section
    from viewer.bench.targets import evaluate, polygon_analysis

    def prose(**numbers):
        r = fake_report(**numbers)
        r["targets"], r["polygon_analysis"] = evaluate(r), polygon_analysis(r["polygons"])
        return bounds_section(r)

    a, b = prose(), prose(lerp_mean=11.0, thesis_median=900.0)
    figure = re.compile(r"\d+(\.\d+)?\s*(ms|%|codes|x\b)")
    for line in a[-3:]:  # how the fast paths got here, tried and dropped
        assert not figure.search(line), line
    assert a[2] != b[2] and a[4] != b[4]  # dynamic / lerp, thesis / fast
    assert "sunvis / lerp" in a[3] and prose(sunvis_mean=20.0)[3] != a[3]
    assert "700 ms a frame" in a[4] and "900 ms a frame" in b[4]
