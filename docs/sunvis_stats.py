"""Measurements of the bake's sun-visibility transitions (viewer/bake/transitions.py), run from the
repository's root (it reuses the tests' direct tracer, tests/sunvis_rays.py):

    python docs/sunvis_stats.py counts [--resolution 1024] [--scenes ...] [--json FILE]
    python docs/sunvis_stats.py thin [--resolution 256] [--factor 8] [--every 1] [--scenes ...] [--json FILE]
    python docs/sunvis_stats.py steps [--resolution 256] [--steps 3,5,7,9] [--json FILE]

``counts``: bakes each scene (direct light only: the transitions do not depend on bounces; N = 128)
and reports the distribution of stored transitions (ramps) per covered texel, the share of texels
above a fixed budget K_T and what an overflow table for them would hold.

``thin``: traces every texel's points at ``factor`` times the sample rate and counts, per point and
sample interval (where the texel faces the sun throughout), how often the point switches more than
the samples show: an even number of switches with the same bit at both samples (a thin occluder's
shadow that comes and goes between two samples: the bake cannot see it) or three or more (the
bisection finds one of them), and how much point-time they cover.

``steps``: bakes at several bisection step counts and measures the error of the reference against
shadow rays traced at random phases between samples (the same points).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # the repository root: tests/

SCENES = ["thesis-room", "five-cubes", "/work/shared/scenes/cornell-box/CornellBox.glb",
          "/work/shared/scenes/sauerbraten-zdm2/zdm2.glb"]
BUDGETS = (2, 3, 4, 6, 8)


def _bake(scene_spec, resolution, samples, progress=False):
    from viewer.bake import BakeSettings, bake
    from viewer.scene import load_scene

    scene = load_scene(scene_spec)
    settings = BakeSettings(resolution=resolution, samples=samples, bounces=0)
    t0 = time.perf_counter()
    result = bake(scene, settings, progress=progress)
    return scene, settings, result, time.perf_counter() - t0


def counts(args):
    from viewer.signal import transitions as svt

    out = {}
    for spec in args.scenes:
        scene, settings, result, seconds = _bake(spec, args.resolution, args.samples)
        sv = svt.load(result.meta, result.arrays)
        per_texel = sv.count[result.arrays["mask"]]
        d = svt.distribution(per_texel)
        budgets = {}
        for k in BUDGETS:
            over = per_texel > k
            # overflow table: the texels with more than K_T keep K_T - 1 in the texture and a link
            budgets[str(k)] = {"texels_over": int(over.sum()), "share_over": float(over.mean()),
                               "overflow_entries": int(np.maximum(per_texel - (k - 1), 0)[over].sum())}
        s = result.stats
        out[Path(spec).stem] = {
            "resolution": args.resolution, "samples": args.samples, "covered_texels": int(per_texel.size),
            "transitions": int(len(sv.start)), "distribution": d, "budgets": budgets,
            "flips": s.sunvis_flips, "search_rays": s.sunvis_rays, "sun_rays": s.sun_rays,
            "search_s": s.sunvis_s, "sun_s": s.sun_s, "bake_s": seconds,
            "bytes": int(sum(result.arrays[k].nbytes for k in svt.KEYS)),
            "ramp_changes": {str(v): int(c) for v, c in zip(*np.unique(np.abs(sv.delta), return_counts=True))},
            "ramp_width_samples": _quantiles((sv.end - sv.start).astype(np.float64) * args.samples),
        }
        print(json.dumps({Path(spec).stem: out[Path(spec).stem]}), flush=True)
    return out


def _quantiles(x):
    if len(x) == 0:
        return {}
    return {q: float(np.quantile(x, float(q))) for q in ("0.5", "0.9", "0.99")} | {"step_share": float(np.mean(x == 0))}


def thin(args):
    from viewer.bake import BakeSettings
    from tests import sunvis_rays as sr
    from viewer.bake.parallel import TracePool
    from viewer.scene import load_scene
    from viewer.light import toward_sun

    out = {}
    n, f = args.samples, args.factor
    for spec in args.scenes:
        scene = load_scene(spec)
        settings = BakeSettings(resolution=args.resolution, samples=n, bounces=0)
        rays = sr.texel_rays(scene, settings)
        t, m = rays.origins.shape[:2]
        totals = {"intervals": 0, "switching": 0, "single": 0, "missed_pairs": 0, "extra_odd": 0,
                  "missed_point_steps": 0, "facing_point_steps": 0}
        t0 = time.perf_counter()
        rows = [(0, t)]
        with TracePool(scene.triangles, rays.origins, sun_bits=True) as pool:
            def bits_at(p):
                pool.submit_sun(rows, toward_sun(p, settings.yaw_deg).astype(np.float32), 0)
                pool.collect(0)
                return np.unpackbits(pool.sun_bits[0], axis=1, bitorder="little")[:, :m].astype(bool)

            for i in range(0, n, args.every):
                lo, hi = i / n, (i + 1) / n
                start = bits_at(lo)
                facing = np.ones(t, dtype=bool)
                switches = np.zeros((t, m), dtype=np.int16)
                fine = [start]
                prev = start
                for k in range(1, f + 1):
                    p = lo + (hi - lo) * k / f
                    facing &= rays.normals @ toward_sun(p, settings.yaw_deg).astype(np.float32) > 0
                    cur = bits_at(p)
                    switches += prev != cur
                    fine.append(cur)
                    prev = cur
                facing &= rays.normals @ toward_sun(lo, settings.yaw_deg).astype(np.float32) > 0
                end = prev
                same = start == end
                sw = switches[facing]
                sm = same[facing]
                totals["intervals"] += sw.size
                totals["switching"] += int((sw > 0).sum())
                totals["single"] += int((sw == 1).sum())
                missed = sm & (sw >= 2)
                totals["missed_pairs"] += int(missed.sum())
                totals["extra_odd"] += int((~sm & (sw >= 3)).sum())
                # the fine steps a missed excursion spends away from the samples' bit
                away = np.zeros_like(sw)
                for b in fine[1:-1]:
                    away += (b[facing] != end[facing]) & missed
                totals["missed_point_steps"] += int(away.sum())
                totals["facing_point_steps"] += sw.size * f
        totals["seconds"] = time.perf_counter() - t0
        flips = totals["switching"] - totals["missed_pairs"]  # point switches the samples show (ends differ)
        totals["missed_pairs_per_flip"] = totals["missed_pairs"] / max(flips, 1)
        totals["extra_odd_per_flip"] = totals["extra_odd"] / max(flips, 1)
        totals["missed_time_share"] = totals["missed_point_steps"] / max(totals["facing_point_steps"], 1)
        out[Path(spec).stem] = {"resolution": args.resolution, "samples": n, "factor": f, "every": args.every,
                                **totals}
        print(json.dumps({Path(spec).stem: out[Path(spec).stem]}), flush=True)
    return out


def steps(args):
    from viewer import constants
    from tests import sunvis_rays as sr
    from viewer.signal import transitions as svt
    from viewer.light import toward_sun

    out = {}
    for spec in args.scenes:
        rows = {}
        for s in args.steps:
            constants.SUNVIS_BISECTION_STEPS = s
            scene, settings, result, seconds = _bake(spec, args.resolution, args.samples)
            sv = svt.load(result.meta, result.arrays)
            rays = sr.texel_rays(scene, settings)
            n, m, yaw = settings.samples, settings.shadow_rays, settings.yaw_deg
            rng = np.random.default_rng(5)
            phases = (rng.choice(n - 1, 48, replace=False) + rng.uniform(0, 1, 48)) / n
            traced, _ = sr.traced_visibility(rays, phases, yaw)
            errs = []
            for k, p in enumerate(phases):
                facing = rays.normals @ toward_sun(p, yaw).astype(np.float32) > 0
                ref = svt.sun_visibility_at(sv, p).reshape(-1)[rays.texels]
                errs.append(np.abs(ref - traced[k])[facing] * m)
            e = np.concatenate(errs)
            rows[str(s)] = {"mean_abs_points": float(e.mean()), "rms_points": float(np.sqrt((e ** 2).mean())),
                            "share_wrong": float((e > 0).mean()), "share_over_1": float((e > 1).mean()),
                            "max_points": float(e.max()), "search_rays": result.stats.sunvis_rays,
                            "search_s": result.stats.sunvis_s, "transitions": int(len(sv.start))}
            print(json.dumps({Path(spec).stem: {str(s): rows[str(s)]}}), flush=True)
        out[Path(spec).stem] = rows
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=("counts", "thin", "steps"))
    parser.add_argument("--scenes", nargs="+", default=None)
    parser.add_argument("--resolution", type=int, default=None)
    parser.add_argument("--samples", type=int, default=128)
    parser.add_argument("--factor", type=int, default=8)
    parser.add_argument("--steps", default="3,5,7,9")
    parser.add_argument("--every", type=int, default=1, help="thin: every how many sample intervals to trace")
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args(argv)
    args.scenes = args.scenes or SCENES
    args.steps = [int(s) for s in args.steps.split(",")]
    args.resolution = args.resolution or {"counts": 1024, "thin": 256, "steps": 256}[args.what]
    result = {"counts": counts, "thin": thin, "steps": steps}[args.what](args)
    if args.json:
        args.json.write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
