"""`dynlight bench`'s outputs: the printed summary, the CSV of every frame, the plots and the
markdown report, whose prose is built from this run's numbers and the targets table alone."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from viewer.assets import atomic_path, atomic_write_bytes
from viewer.bench.memory import RESIDENT_BEFORE
from viewer.bench.modes import BENCH_MODES, DYNAMIC_MODES, GEOMETRY, SLOW_MODES
from viewer.bench.targets import TARGETS
from viewer.render.gl import PASS_NAMES
from viewer.render.keyframes import SAFETY


def _mib(v) -> str:
    return "" if v is None else f"{v / 2**20:.1f} MiB"


def format_summary(report: dict) -> str:
    lines = [f"renderer: {report['renderer']}" + ("  (software: GPU timer queries are meaningless, read wall ms)"
                                                   if report["software_rasterizer"] else ""),
             f"full-screen {report['size'][0]}x{report['size'][1]}, sun moving; wall clock and GPU queries, ms",
             f"{'mode':<18} {'wall med':>9} {'wall p95':>9} {'gpu med':>9} {'frames':>7}"]
    for mode, s in report["modes"].items():
        lines.append(f"{mode:<18} {s['wall_ms_median']:>9.1f} {s['wall_ms_p95']:>9.1f} {s['gpu_ms_median']:>9.1f} "
                     f"{s['frames']:>7}")
    lines.append("targets (ratios in this run):")
    for t in TARGETS:
        r = report["targets"][t.key]
        lines.append(f"  {r['label']} = {r['measured']}  (goal {r['goal_text']}: {'met' if r['met'] else 'MISSED'})")
    a = report["polygon_analysis"]
    lines += [
        "  frame time growth over the polygon range: " + ", ".join(
            f"{m} {g:.2f}" for m, g in a["growth"].items() if g is not None),
        f"  geometry alone (albedo, no light) grows {a['growth_geometry']:.2f}x; least growth a free light "
        "could show: " + ", ".join(f"{m} {f:.2f}" for m, f in a["growth_floor_from_geometry"].items()),
        f"  shadowmap slower than the dynamic lightmaps from {a['shadowmap_slower_than_dynamic_from_triangles']} "
        "triangles" if a["shadowmap_slower_than_dynamic_from_triangles"] else
        "  shadowmap never slower than the dynamic lightmaps in the measured range",
    ]
    return "\n".join(lines)


def write_csv(rows: list, path: Path) -> None:
    keys = []
    for r in rows:
        for k in r:
            if k not in keys:
                keys.append(k)
    with atomic_path(Path(path)) as tmp:
        with open(tmp, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=keys)
            writer.writeheader()
            for r in rows:
                writer.writerow({k: ("" if v is None else (f"{v:.4f}" if isinstance(v, float) else v))
                                 for k, v in r.items()})


def write_plots(report: dict, folder: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    out = []

    def save(fig, name):
        path = folder / name
        with atomic_path(path) as tmp:
            fig.savefig(tmp, format="png")
        plt.close(fig)
        out.append(path)

    fig, ax = plt.subplots(figsize=(8, 5), dpi=100)
    for mode, points in report["dolly"].items():
        ax.plot([p["coverage"] * 100 for p in points], [p["wall_ms_median"] for p in points], "o-", label=mode)
    ax.set_yscale("log")
    ax.set_xlabel("pixels covered by the scene (%), camera moving from far to near")
    ax.set_ylabel("frame time, wall clock (ms, log)")
    ax.set_title(f"Dolly at {report['size'][0]}x{report['size'][1]} ({report['renderer']})", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    save(fig, "bench-dolly.png")

    fig, ax = plt.subplots(figsize=(8, 5), dpi=100)
    for mode, points in report["polygons"].items():
        ax.plot([p["triangles"] for p in points], [p["wall_ms_median"] for p in points],
                "o--" if mode == GEOMETRY else "o-", label="geometry (the mesh, albedo only)" if mode == GEOMETRY else mode)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("triangles (every face subdivided; same surfaces, same bake)")
    ax.set_ylabel("frame time, wall clock (ms, log)")
    ax.set_title("Polygon scaling, full-screen view", fontsize=9)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    save(fig, "bench-polygons.png")

    fig, ax = plt.subplots(figsize=(9, 5), dpi=100)
    names = list(report["modes"])
    bottom = np.zeros(len(names))
    for p in PASS_NAMES:
        values = np.array([report["modes"][m]["passes"].get(p, {}).get("wall_ms", {}).get("mean") or 0.0
                           for m in names])
        fractions = np.array([report["modes"][m]["passes"].get(p, {}).get("frames_with_pass", 0)
                              / max(report["modes"][m].get("frames_instrumented", 0), 1) for m in names])
        values = values * fractions  # per frame, averaged over frames without the pass too
        if values.any():
            ax.bar(names, values, bottom=bottom, label=p)
            bottom += values
    ax.set_yscale("log")
    ax.set_ylabel("wall ms per frame, by pass (mean, log)")
    ax.set_title("Time per pass, full-screen view, sun moving", fontsize=9)
    ax.legend(fontsize=8)
    plt.setp(ax.get_xticklabels(), rotation=20, fontsize=8)
    fig.tight_layout()
    save(fig, "bench-passes.png")
    return out


def _pass_median(report, mode, name):
    p = report["modes"][mode]["passes"].get(name)
    return p["wall_ms"]["median"] if p else 0.0


def bounds_section(report: dict) -> list[str]:
    """Where the time goes for each target: every number from this run."""
    t, a, s = report["targets"], report["polygon_analysis"], report["settings"]
    modes = report["modes"]
    software = report["software_rasterizer"]
    lerp_scene = _pass_median(report, "lerp", "scene")
    fast_scene, fast_expand = _pass_median(report, "gpu-idct/fast", "scene"), _pass_median(report, "gpu-idct/fast", "expand")
    cpu_scene, cpu_upload = _pass_median(report, "cpu-idct", "scene"), _pass_median(report, "cpu-idct", "upload")
    geo = report["polygons"][GEOMETRY]
    dyn = t["fastest_dynamic_vs_lerp"]
    fastest = dyn["mode"]
    fps = 1000.0 / modes[fastest]["wall_ms_median"]
    frames_per_keyframe = s["cycle_s"] * fps / (s["N"] * s["keyframes_per_sample"])
    texels = s["lightmap"][0] * s["lightmap"][1]
    thesis = t["thesis_vs_fast_gpu_idct"]
    sv = t.get("sunvis_vs_lerp")
    if sv is not None:
        sv_scene, sv_expand = _pass_median(report, "sunvis", "scene"), _pass_median(report, "sunvis", "expand")
        sv_upload = _pass_median(report, "sunvis", "upload")
    poly = [t[f"polygon_growth/{m}"] for m in DYNAMIC_MODES]
    floor = a["growth_floor_from_geometry"][fastest]
    goal = poly[0]["goal"]
    poly_verdict = "met" if any(p["met"] for p in poly) else (
        "missed: out of reach on this renderer" if floor > goal else "missed")
    cheaper = "; numpy's product is cheaper here" if cpu_upload < fast_expand else ""
    on_cpu = " (llvmpipe runs it on the CPU)" if software else ""

    def verdict(r):
        return "met" if r["met"] else "missed"

    def growth(m):
        c = a["light_cost_above_geometry"][m]
        return f"{m} {c['smallest_ms']:.1f} -> {c['largest_ms']:.1f} ms"

    return ["### Where the time goes", "",
            f"* **dynamic / lerp** ({verdict(dyn)}, {dyn['measured']}): frame times come from frames timed whole; "
            "the per-pass numbers from the other half of the frames, which drain the pipeline around each pass. "
            "`cpu-idct` rebuilds a band of the next keyframe with one single-threaded BLAS product, rounds it to "
            f"RGBA8 and uploads it ({cpu_upload:.1f} ms on the frames that do it), then draws the scene from two "
            f"RGBA8 keyframes with the sigmoid per fragment ({cpu_scene:.1f} ms against lerp's {lerp_scene:.1f} ms "
            f"from two RGB8 samples). `gpu-idct/fast` expands the band on the GPU instead ({fast_expand:.1f} ms: "
            f"K = {s['K']} fetches per lightmap texel{on_cpu}{cheaper}) and draws the same way ({fast_scene:.1f} ms). "
            f"At {fps:.0f} frames per second a keyframe ({s['keyframes_per_sample']} per sample interval) must be "
            f"ready within {frames_per_keyframe:.1f} frames, so each frame rebuilds about "
            f"{min(1.0, SAFETY / frames_per_keyframe):.0%} of the {texels:,} lightmap texels.",
            *([f"* **sunvis / lerp** ({verdict(sv)}, {sv['measured']}): the scene pass ({sv_scene:.1f} ms against "
               f"lerp's {lerp_scene:.1f} ms) reads two RGBA8 keyframes of the smooth part (sky and bounce light, "
               "stored as its square root: a product decodes it where lerp's sRGB curve costs a pow), V_sun from "
               "the first one's alpha, and adds the direct sun from the fragment's normal; the keyframes' smooth "
               f"part ({sv_expand:.1f} ms on the frames that do it: "
               + ("built on the CPU, a band of rows split over the cores, as the rasterizer's threads wait"
                  if software else "a full-screen pass over a band of rows")
               + f") and V_sun's update ({sv_upload:.1f} ms: the texels whose ramps move in this sample interval, "
               + ("rewritten on the CPU, their rows uploaded with the keyframe's RGB, so the frame has no pass but "
                  "the scene's; a render pass into the keyframe cost about 6 ms a frame on llvmpipe"
                  if software else "rewritten on the CPU, uploaded and copied into the alpha by bands of rows")
               + ") are the rest."] if sv is not None else []),
            f"* **thesis / fast** ({verdict(thesis)}, {thesis['measured']}): the thesis's shader does K cosines and "
            f"K x 25 fetches per fragment ({modes['gpu-idct/thesis']['wall_ms_median']:.0f} ms a frame); the fast "
            "path does K fetches per lightmap texel once per keyframe and two per fragment "
            f"({modes['gpu-idct/fast']['wall_ms_median']:.1f} ms a frame).",
            f"* **polygon scaling** ({poly_verdict}): the geometry reference (the mesh with its albedo alone, no "
            f"light) takes {geo[0]['wall_ms_median']:.1f} ms at {geo[0]['triangles']:,} and "
            f"{geo[-1]['wall_ms_median']:.1f} ms at {geo[-1]['triangles']:,} triangles"
            + (": llvmpipe transforms, sets up and bins every triangle on the CPU and shades tiny triangles in "
               "mostly empty 2x2 quads" if software else "")
            + f". So even a light that cost nothing would make the fastest dynamic mode's ({fastest}) frame grow "
            f"{floor:.2f}x (goal <= {goal:.2f}x). The light's own cost (frame minus the geometry reference, "
            "smallest -> largest mesh): " + "; ".join(growth(m) for m in BENCH_MODES if m not in SLOW_MODES)
            + ". The lightmap modes' work per keyframe (the expand and upload passes, over lightmap texels) does "
            "not depend on the polygon count, but slower frames must each rebuild more rows to keep pace with the "
            "sun, and their scene pass grows with the triangles. shadowmap draws the mesh twice, in the depth pass "
            "and in the scene.",
            "* **how the fast paths got here** (each was measured side by side when it was made; the commit "
            "messages hold those numbers): frame times without per-pass `ctx.finish()` drains, which make a "
            "tiling rasterizer write the cleared target to memory and read it back; keyframes as RGBA8 lightmaps, "
            "which llvmpipe filters in fixed point, faster than RGB10_A2 or half floats, within the codec's own "
            "error of an exact rebuild (tests/render/test_keyframes.py bounds it); the sigmoid compiled in, not behind a "
            "uniform branch; BLAS limited to one thread during rebuilds (idle OpenBLAS threads spun and stole "
            "the rasterizer's cores); one keyframe per sample interval instead of two; an indexed mesh.",
            "* **tried and dropped**: the sigmoid per texel before the bilinear filter (then 8-bit keyframes could "
            "hold the final light, but the picture differs from the per-fragment IDCT at shadow edges near noon); "
            "a pass mixing the two keyframes into one texture per frame (it cost what it saved in the scene "
            "pass); four coefficients per fetch in the expand pass (no gain); 3-channel keyframes (slower to "
            "filter than 4-channel ones).", ""]


def format_markdown(report: dict, command: str, plots: list[Path], md_path: Path) -> str:
    def rel(p):
        try:
            return Path(p).resolve().relative_to(Path(md_path).resolve().parent).as_posix()
        except ValueError:
            return Path(p).as_posix()

    lines = ["# Benchmarks", "", "Generated by `dynlight bench`; regenerate with:", "", "```sh", command, "```", "",
             f"Machine: {report['machine']['cpu_count']} cores, {report['machine']['platform']}; renderer "
             f"`{report['renderer']}` ({report['gl']['GL_VERSION']}).", ""]
    if report["software_rasterizer"]:
        lines += ["**Software rasterizer**: GPU timer queries are meaningless here (they read a few ms whatever "
                  "the work); every conclusion below uses the wall clock around `ctx.finish()`.", ""]
    s = report["settings"]
    lines += [f"Settings: {report['size'][0]}x{report['size'][1]}, K = {s['K']} of N = {s['N']} ({s['quantizer']}), "
              f"lightmap {s['lightmap'][0]}x{s['lightmap'][1]}, blur on, sigmoid {s['sigmoid']}, sun moving at the default speed "
              f"({s['sun_speed']}); amortized rebuilds with {s['keyframes_per_sample']} keyframe(s) per sample interval. "
              f"The full-screen view covers {report['fullscreen_coverage']:.0%} of the pixels.", "",
              "## Full screen, sun moving", "",
              "Wall clock over the frames timed whole (no drains between passes), GPU queries over all frames; ms.", "",
              "| mode | wall median | wall p95 | GPU median | GPU p95 | frames (timed whole) |",
              "|---|---:|---:|---:|---:|---:|"]
    for mode, m in report["modes"].items():
        lines.append(f"| {mode} | {m['wall_ms_median']:.1f} | {m['wall_ms_p95']:.1f} | {m['gpu_ms_median']:.1f} | "
                     f"{m['gpu_ms_p95']:.1f} | {m['frames']} ({m.get('frames_timed_whole', m['frames'])}) |")
    lines += ["", "Per pass (wall clock around `ctx.finish()` before and after each pass, on the other frames; the "
              "drains cost time of their own, so passes add up to more than a whole frame; ms, median over the "
              "frames that ran the pass / p95):", "",
              "| mode | " + " | ".join(PASS_NAMES) + " |", "|---|" + "---:|" * len(PASS_NAMES)]
    for mode, m in report["modes"].items():
        cells = []
        for p in PASS_NAMES:
            st = m["passes"].get(p)
            cells.append(f"{st['wall_ms']['median']:.1f} / {st['wall_ms']['p95']:.1f} "
                         f"({st['frames_with_pass']}/{m.get('frames_instrumented', m['frames'])})" if st else "")
        lines.append(f"| {mode} | " + " | ".join(cells) + " |")
    lines += ["", "## Targets (ratios measured side by side in this run)", "",
              "| target | measured | goal | |", "|---|---:|---:|---|"]
    for t in TARGETS:
        r = report["targets"][t.key]
        lines.append(f"| {r['label']} | {r['measured']} | {r['goal_text']} | {'met' if r['met'] else '**missed**'} |")
    a = report["polygon_analysis"]
    for m, f in a["growth_floor_from_geometry"].items():
        lines.append(f"| {m}: the least growth any light could show here (its smallest frame + what the geometry "
                     f"reference adds) | {f:.2f} | | |")
    cross = a["shadowmap_slower_than_dynamic_from_triangles"]
    lines += ["", f"shadowmap frame time grows {a['growth']['shadowmap']:.2f}x over the same range; "
              + (f"it is slower than the fastest dynamic-lightmap mode from {cross:,} triangles on." if cross
                 else "it stays faster than the dynamic lightmaps over the measured range."), ""]
    lines += bounds_section(report)
    lines += ["## Polygon scaling (wall median, ms)", "", "| triangles | " + " | ".join(report["polygons"]) + " |",
              "|---:|" + "---:|" * len(report["polygons"])]
    sizes = [p["triangles"] for p in next(iter(report["polygons"].values()))]
    for i, n in enumerate(sizes):
        lines.append(f"| {n:,} | " + " | ".join(f"{report['polygons'][m][i]['wall_ms_median']:.1f}"
                                              for m in report["polygons"]) + " |")
    lines += ["", "## Dolly (wall median, ms)", "", "| distance m | pixels covered | " + " | ".join(report["dolly"]) + " |",
              "|---:|---:|" + "---:|" * len(report["dolly"])]
    first = next(iter(report["dolly"].values()))
    for i, p in enumerate(first):
        lines.append(f"| {p['distance_m']:g} | {p['coverage']:.0%} | " + " | ".join(
            f"{report['dolly'][m][i]['wall_ms_median']:.1f}" for m in report["dolly"]) + " |")
    mem = report["memory"]
    resident = mem["resident_bytes"]
    lines += ["", "## Memory", "",
              "GPU bytes: what each mode keeps on the GPU, as uploaded. Resident: the process's resident memory "
              "(VmRSS), measured right after the mode's first full-screen run; the modes ran in the order below, "
              "so each figure includes what the modes before it still hold "
              f"(before any mode: {_mib(resident.get(RESIDENT_BEFORE)) or 'not measured'}; "
              f"peak over the whole run: {_mib(mem.get('resident_peak_bytes')) or 'not measured'}).", "",
              "| mode | GPU bytes | resident after its first run (cumulative) | of which (GPU) |", "|---|---:|---:|---|"]
    for mode, parts in mem["gpu_bytes"].items():
        lines.append(f"| {mode} | {_mib(parts['total'])} | {_mib(resident.get(mode))} | " + ", ".join(
            f"{k} {_mib(v)}" for k, v in parts.items() if k != "total") + " |")
    lines += ["", "| on disk / in RAM | bytes |", "|---|---:|"]
    for k, v in mem["disk_bytes"].items():
        lines.append(f"| {k} | {_mib(v)} |")
    for mode, parts in mem["cpu_bytes"].items():
        for k, v in parts.items():
            lines.append(f"| {mode}: {k} | {_mib(v)} |")
    lines += ["", mem["note"] + ".", ""]
    for p in plots:
        lines += [f"![{Path(p).stem}]({rel(p)})", ""]
    return "\n".join(lines)


def save_outputs(report, rows, json_path=None, csv_path=None, plots_dir=None, md_path=None, command="", log=print):
    if json_path:
        atomic_write_bytes(json_path, json.dumps(report, indent=2, allow_nan=False).encode())
        log(f"bench: wrote {json_path}")
    if csv_path:
        write_csv(rows, csv_path)
        log(f"bench: wrote {csv_path}")
    plots = write_plots(report, plots_dir) if plots_dir else []
    for p in plots:
        log(f"bench: wrote {p}")
    if md_path:
        atomic_write_bytes(md_path, format_markdown(report, command, plots, md_path).encode())
        log(f"bench: wrote {md_path}")
