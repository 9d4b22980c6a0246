"""The benchmark's speed targets, as one table, and the numbers derived from the polygon runs.

Every target is a ratio of two wall-clock numbers measured side by side in one run, with a goal
(``kind`` "max": the ratio must not exceed it; "min": it must reach it). The report, the summary
and the JSON all read this table: a new target is one more row.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

from viewer.bench.modes import BENCH_MODES, DYNAMIC_MODES, FAST_GPU_MODE, GEOMETRY, SLOWEST_MODE  # noqa: F401


@dataclass(frozen=True)
class Target:
    key: str  # the entry in report["targets"]
    label: str  # what is compared; formatted with the measure's extra fields
    goal: float
    kind: str  # "max" or "min"
    clock: str
    measure: Callable[[dict], dict]  # report -> {"ratio": float, other fields the label names}
    fmt: str = "{:.2f}"  # how the ratio is printed

    def evaluate(self, report: dict) -> dict:
        m = self.measure(report)
        ratio = m["ratio"]
        met = ratio is not None and (ratio <= self.goal if self.kind == "max" else ratio >= self.goal)
        return {**m, "label": self.label.format(**m), "goal": self.goal, "kind": self.kind, "met": bool(met),
                "clock": self.clock, "measured": None if ratio is None else self.fmt.format(ratio),
                "goal_text": ("<= " if self.kind == "max" else ">= ") + self.fmt.format(self.goal)}


def _fastest_dynamic_vs_lerp(report):
    modes = report["modes"]
    fastest = min(DYNAMIC_MODES, key=lambda m: modes[m]["wall_ms_mean"])
    return {"mode": fastest, "ratio": modes[fastest]["wall_ms_mean"] / modes["lerp"]["wall_ms_mean"]}


def _mode_vs_lerp(mode):
    def measure(report):
        modes = report["modes"]
        return {"mode": mode, "ratio": modes[mode]["wall_ms_mean"] / modes["lerp"]["wall_ms_mean"]}

    return measure


def _thesis_vs_fast(report):
    modes = report["modes"]
    return {"ratio": modes[SLOWEST_MODE]["wall_ms_median"] / modes[FAST_GPU_MODE]["wall_ms_median"]}


def _rebuild_vs_read(report):
    c = report["cpu_rebuild"]
    return {"ratio": c["rebuild_ms"] / c["read_ms"], "mib": c["bytes"] / 2**20, "rebuild_ms": c["rebuild_ms"],
            "read_ms": c["read_ms"]}


def _growth(points) -> float | None:
    first, last = points[0]["wall_ms_median"], points[-1]["wall_ms_median"]
    return last / first if first else None


def _polygon_growth(mode):
    def measure(report):
        return {"mode": mode, "ratio": _growth(report["polygons"][mode])}

    return measure


POLYGON_GOAL = 1.10

TARGETS = (
    Target("fastest_dynamic_vs_lerp", "fastest dynamic-lightmap mode ({mode}) / lerp, mean frame", 1.25, "max",
           "wall, mean over the full-screen run", _fastest_dynamic_vs_lerp),
    Target("sunvis_vs_lerp", "sunvis (exact shadows at the phase) / lerp, mean frame", 1.25, "max",
           "wall, mean over the full-screen run", _mode_vs_lerp("sunvis")),
    Target("thesis_vs_fast_gpu_idct", f"{SLOWEST_MODE} / {FAST_GPU_MODE}, median frame", 50.0, "min",
           "wall, medians", _thesis_vs_fast, fmt="{:.0f}x"),
    Target("cpu_rebuild_vs_read", "cpu-idct full rebuild / numpy reading the same {mib:.0f} MiB "
           "({rebuild_ms:.1f} / {read_ms:.1f} ms)", 1.5, "max", "wall, best of several", _rebuild_vs_read),
    *(Target(f"polygon_growth/{m}", "{mode} frame time, largest / smallest polygon count", POLYGON_GOAL, "max",
             "wall, medians", _polygon_growth(m)) for m in DYNAMIC_MODES),
)


def evaluate(report: dict) -> dict:
    """{target key: the measured ratio, the goal and whether it is met} for every row of TARGETS."""
    return {t.key: t.evaluate(report) for t in TARGETS}


def polygon_analysis(polygons: dict) -> dict:
    """What the polygon runs say beyond the targets: every mode's growth, the geometry reference's,
    the light's own cost (frame minus the geometry reference), the least growth any light could
    show here, and the triangle count from which shadowmap is slower than the dynamic lightmaps."""
    geo = polygons[GEOMETRY]
    geo_first, geo_last = geo[0]["wall_ms_median"], geo[-1]["wall_ms_median"]
    above = {}
    for m in BENCH_MODES:
        first, last = polygons[m][0]["wall_ms_median"], polygons[m][-1]["wall_ms_median"]
        above[m] = {"smallest_ms": first - geo_first, "largest_ms": last - geo_last,
                    "growth": (last - geo_last) / (first - geo_first) if first > geo_first else None}
    # the least growth any lighting could show: the smallest frame plus what the geometry alone adds
    floor = {m: (polygons[m][0]["wall_ms_median"] + geo_last - geo_first) / polygons[m][0]["wall_ms_median"]
             for m in DYNAMIC_MODES}
    crossover = None
    for i, entry in enumerate(polygons["shadowmap"]):
        if entry["wall_ms_median"] > min(polygons[m][i]["wall_ms_median"] for m in DYNAMIC_MODES):
            crossover = entry["triangles"]
            break
    return {"growth": {m: _growth(polygons[m]) for m in BENCH_MODES}, "growth_geometry": _growth(geo),
            "goal_max": POLYGON_GOAL, "growth_floor_from_geometry": floor, "light_cost_above_geometry": above,
            "shadowmap_slower_than_dynamic_from_triangles": crossover}
