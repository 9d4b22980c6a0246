"""The bake's sun-visibility transitions (viewer/bake/transitions.py): V_sun at any phase.

The reference ``sun_visibility_at`` is checked against the bake's own V_sun at the samples (to the
byte of the stored samples), against shadow rays traced directly at phases between the samples
(the same jittered points), over the wrap interval, and on damaged files.
"""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from tests.conftest import SMALL_RESOLUTION, SMALL_SAMPLES, run_cli
from viewer import constants
from viewer.assets import write_npz
from viewer.bake.bakefile import read_bake
from viewer.bake import BakeSettings
from tests import sunvis_rays as sr
from viewer.bake import transitions as tr
from viewer.signal import transitions as svt
from viewer.errors import UserError
from viewer.light import toward_sun


@pytest.fixture(scope="module")
def sunvis(small_bake):
    meta, arrays = small_bake
    return svt.load(meta, arrays)


@pytest.fixture(scope="module")
def rays(small_bake):
    """The small bake's jittered points, rebuilt from its scene and settings."""
    from viewer.scene import builtin_scene

    meta, arrays = small_bake
    settings = BakeSettings(resolution=meta["resolution"], samples=meta["N"], shadow_rays=meta["shadow_rays"],
                            bounces=0)
    r = sr.texel_rays(builtin_scene(meta["scene"]), settings)
    assert np.array_equal(r.mask, arrays["mask"])
    return r


def _facing(rays, phase, yaw):
    return rays.normals @ toward_sun(phase, yaw).astype(np.float32) > 0.0


def _errors(sunvis, rays, phases, yaw, m):
    """Per phase: |reference - directly traced V| on the texels facing the sun, and whether each
    such texel is inside one of its ramps (start < p < end)."""
    traced, _ = sr.traced_visibility(rays, phases, yaw)
    counts = sunvis.count.reshape(-1)[rays.texels]
    offsets = sunvis.offset.reshape(-1)[rays.texels]
    owner = np.repeat(np.arange(len(rays.texels)), counts)
    ramp = np.concatenate([np.arange(o, o + c) for o, c in zip(offsets, counts)])
    out = []
    for k, p in enumerate(phases):
        facing = _facing(rays, p, yaw)
        ref = svt.sun_visibility_at(sunvis, p).reshape(-1)[rays.texels]
        inside = np.zeros(len(ref), dtype=bool)
        inside[owner[(sunvis.start[ramp] < p) & (sunvis.end[ramp] > p)]] = True
        out.append((np.abs(ref - traced[k])[facing] * m, inside[facing]))
    return out


def test_meta_records_the_search(small_bake, sunvis):
    meta, arrays = small_bake
    sv = meta["sunvis"]
    assert sv["points"] == meta["shadow_rays"] == sunvis.points
    assert sv["bisection_steps"] == constants.SUNVIS_BISECTION_STEPS
    assert sv["ramp_tolerance_points"] == constants.SUNVIS_RAMP_TOLERANCE
    assert sv["transitions"] == len(sunvis.start) > 1000
    assert meta["sun_transitions"] is True
    assert arrays["sunvis_delta"].dtype == np.int8 and arrays["sunvis_v0"].dtype == np.uint8


def test_reference_is_the_bakes_own_visibility_at_every_sample(small_bake, sunvis, rays):
    """(a) At each sample phase, the reference's direct light SUN_RGB max(N.s, 0) V (+ the sky),
    encoded as the bake encodes it, is the stored sample to the byte; and V itself equals V traced
    at that phase from the same points wherever the texel faces the sun."""
    from viewer.color import ENCODE_LUT_SIZE, encode_index_u8
    from viewer.dilate import nearest_covered
    from viewer.light import sky_scale

    meta, arrays = small_bake
    n, m, yaw = meta["N"], meta["shadow_rays"], meta["yaw_deg"]
    nearest = nearest_covered(arrays["mask"])
    normal = arrays["normal"].reshape(-1, 3)
    sky = arrays["sky_visibility"].reshape(-1)[nearest]
    lut = np.float32(ENCODE_LUT_SIZE * (1.0 - 1e-6))
    sun_index = np.asarray(constants.SUN_RGB, dtype=np.float32) * lut
    sky_index = sky[:, None] * (np.asarray(constants.SKY_RGB, dtype=np.float32) * lut)
    traced, _ = sr.traced_visibility(rays, np.arange(n) / n, yaw)
    for i in range(n):
        for phase in (i / n, float(arrays["phase"][i])):  # float64 i / N and the file's float32 phase
            v = svt.sun_visibility_at(sunvis, phase).reshape(-1)
            assert np.array_equal(v * m, np.round(v * m)), "V is not a whole number of points at a sample"
            facing = _facing(rays, i / n, yaw)
            assert np.array_equal(v[rays.texels][facing], traced[i][facing]), f"sample {i}"
        ndotl = np.maximum(normal @ arrays["toward_sun"][i], np.float32(0))
        direct = (v * ndotl)[nearest]
        index = direct[:, None] * sun_index + sky_index * np.float32(sky_scale(arrays["phase"][i]))
        got = encode_index_u8(index.astype(np.int32)).reshape(arrays["samples"][i].shape)
        assert np.array_equal(got, arrays["samples"][i]), f"sample {i}: the reference is not the bake's V_sun"


def test_reference_matches_shadow_rays_between_samples(small_bake, sunvis, rays):
    """(b) At random phases between samples, the reference is V traced at that phase from the same
    points, up to the ramps: wrong by at most 2 points, by more than 1 point only inside a ramp, and
    wrong at all on a small share of texels (measured: 0.7 %), mean error 0.002 points."""
    meta, _ = small_bake
    n, m, yaw = meta["N"], meta["shadow_rays"], meta["yaw_deg"]
    rng = np.random.default_rng(5)
    phases = (np.arange(n - 1) + rng.uniform(0.02, 0.98, n - 1)) / n  # one in each interval but the last
    phases = np.concatenate([phases, rng.uniform(0, (n - 1) / n, 24)])
    errors = _errors(sunvis, rays, phases, yaw, m)
    err = np.concatenate([e for e, _ in errors])
    inside = np.concatenate([i for _, i in errors])
    assert err.size > 100_000
    assert err.max() <= 2.0
    assert np.all(err[~inside] <= 1.0), "an error above one point outside any ramp"
    assert (err > 0).mean() < 0.02
    assert err.mean() < 0.005
    # inside ramps the line through the middle of each step of the staircase: measured 0.29 points
    # on average (a ramp from the first switch to the last: 0.42)
    assert err[inside].mean() < 0.35
    # outside ramps only the bisection's precision is left: far rarer than inside
    assert (err[~inside] > 0).mean() < 0.1 * (err[inside] > 0).mean()
    # the test has teeth: between samples V does change on many texels
    changed = np.mean([np.mean(svt.sun_visibility_at(sunvis, p) != svt.sun_visibility_at(sunvis, np.floor(p * n) / n))
                       for p in phases[:8]])
    assert changed > 0.001


def test_wrap_interval_continues_to_sunset(small_bake, sunvis, rays):
    """(c) Between the last sample (N - 1) / N and the cycle's end, V follows the sun down to the
    horizon (transitions found against p = 1, which is traced), not a blend into sunrise."""
    meta, _ = small_bake
    n, m, yaw = meta["N"], meta["shadow_rays"], meta["yaw_deg"]
    last = (n - 1) / n
    assert np.sum(sunvis.start >= last) > 50, "no transition in the wrap interval"
    phases = last + (np.arange(1, 12) / 12) / n
    errors = _errors(sunvis, rays, phases, yaw, m)
    err = np.concatenate([e for e, _ in errors])
    inside = np.concatenate([i for _, i in errors])
    assert err.max() <= 2.0 and np.all(err[~inside] <= 1.0) and err.mean() < 0.01
    # at p = 1 (sunset) it is the traced V exactly, and far from sunrise's V on many texels
    traced, _ = sr.traced_visibility(rays, [1.0], yaw)
    end = svt.sun_visibility_at(sunvis, 1.0).reshape(-1)[rays.texels]
    facing = _facing(rays, 1.0, yaw)
    assert np.array_equal(end[facing], traced[0][facing])
    sunrise = svt.sun_visibility_at(sunvis, 0.0).reshape(-1)[rays.texels]
    near_end = svt.sun_visibility_at(sunvis, 1.0 - 1e-4 / n).reshape(-1)[rays.texels]
    assert np.mean(np.abs(near_end - sunrise) > 0.5) > 0.05
    assert np.mean(np.abs(near_end - end)[facing] > 0) < 0.01


def test_every_texel_has_keys_and_uncovered_ones_copy_their_neighbour(small_bake, sunvis):
    from viewer.dilate import nearest_covered

    meta, arrays = small_bake
    nearest = nearest_covered(arrays["mask"])
    for key in ("sunvis_v0", "sunvis_offset", "sunvis_count"):
        flat = arrays[key].reshape(-1)
        assert np.array_equal(flat, flat[nearest]), key
    counts = arrays["sunvis_count"][arrays["mask"]]
    assert counts.sum() == len(sunvis.start)  # the covered texels' ranges tile the flat arrays
    starts = arrays["sunvis_offset"][arrays["mask"]]
    order = np.argsort(starts)
    assert np.array_equal(starts[order][1:], (starts + counts)[order][:-1])
    for a, c in zip(starts[:300], counts[:300]):  # sorted by start within a texel
        assert np.all(np.diff(sunvis.start[a:a + c]) >= 0)


def test_transitions_do_not_change_the_samples(small_bake):
    """The search only adds keys: the same bake without it has the same bytes in every other key."""
    from viewer.bake import bake
    from viewer.scene import builtin_scene

    meta, arrays = small_bake
    off = bake(builtin_scene("thesis-room"), BakeSettings(resolution=SMALL_RESOLUTION, samples=SMALL_SAMPLES,
                                                           bounces=0, sun_transitions=False), progress=False)
    assert not any(k.startswith("sunvis") for k in off.arrays) and "sunvis" not in off.meta
    for key, value in off.arrays.items():
        assert np.array_equal(value, arrays[key]), key


def test_trace_pool_bits_and_bisection_match_one_process():
    """Helper processes give the same fractions (with and without bits), bits and switch phases
    as one process; the fraction is the bake's sun_visibility to the bit."""
    from viewer.bake.parallel import TracePool
    from viewer.bake.raytrace import OcclusionTracer, sun_visibility
    from viewer.scene import builtin_scene

    scene = builtin_scene("thesis-room")
    rng = np.random.default_rng(3)
    t, m = 2000, 8
    origins = np.ascontiguousarray(np.c_[rng.uniform(-5, 5, (t * m, 2)), np.full(t * m, 0.002)]
                                   .reshape(t, m, 3), dtype=np.float32)
    rows = [(0, 900), (1000, 2000)]
    sun = toward_sun(0.2, 30.0).astype(np.float32)
    plain = sun_visibility(OcclusionTracer(scene.triangles), origins, sun)
    point = rng.integers(0, 900 * m, 5000)
    lo = np.full(5000, 0.2)
    results = []
    for workers in (0, 2):
        with TracePool(scene.triangles, origins, workers=workers, sun_bits=True) as pool:
            pool.submit_sun(rows, sun, 1)
            frac = pool.collect(1)
            bits = pool.sun_bits[1].copy()
            before = ((bits.reshape(-1)[point // 8] >> (point % 8)) & 1).astype(bool)
            pool.submit_bisect(point, before, lo, lo + 0.1, np.full(5000, 6), 30.0)
            pool.submit_bisect(point[:10], before[:10], lo[:10], lo[:10] + 0.1, np.full(10, 3), 30.0)
            switch, short = pool.collect_bisect(), pool.collect_bisect()
            results.append((frac, bits, switch, short, pool.rays))
    (f0, b0, s0, q0, r0), (f1, b1, s1, q1, r1) = results
    assert np.array_equal(f0, f1) and np.array_equal(b0, b1) and np.array_equal(s0, s1) and np.array_equal(q0, q1)
    assert r0 == r1 == 1900 * m + 5000 * 6 + 10 * 3
    assert np.array_equal(f0[:900], plain[:900]) and np.array_equal(f0[1000:], plain[1000:])
    visible = np.unpackbits(b0, axis=1, bitorder="little")[:, :m]
    assert np.array_equal(visible.sum(axis=1)[:900] / m, f0[:900])
    assert 0.05 < (f0[:900] < 1).mean() < 0.95 and np.all(b0[900:1000] == 0)


def test_bisection_finds_a_switch_to_its_precision():
    rng = np.random.default_rng(0)
    truth = rng.uniform(0.1, 0.2, 20_000)
    lo, hi = np.full(truth.shape, 0.1), np.full(truth.shape, 0.2)
    before = rng.random(truth.shape) < 0.5
    points = np.arange(len(truth))

    def visible(p, phase):
        return np.where(phase < truth[p], before[p], ~before[p])

    for steps in (1, 5, 9):
        found = tr.bisect(visible, points, before, lo, hi, steps)
        assert np.abs(found - truth).max() <= 0.1 * 2.0 ** -(steps + 1) + 1e-15
    per_flip = np.where(np.arange(len(truth)) % 2 == 0, 3, 8)
    found = tr.bisect(visible, points, before, lo, hi, per_flip)
    assert np.all(np.abs(found - truth) <= 0.1 * 2.0 ** -(per_flip + 1) + 1e-15)


def _slow_ramps(key, switch, sign, cell, cell_lo, cell_hi, tolerance):
    """make_ramps, one run at a time in plain Python: recursive splits at the widest gap."""
    out = []

    def fit(ts, lo, hi):
        d = len(ts)
        s = e = ts[0]
        if d > 1 and ts[-1] > ts[0]:  # least squares through (t_k, k - 1/2)
            slope, icpt = np.polyfit(ts, np.arange(d) + 0.5, 1)
            s, e = max(-icpt / slope, lo), min((d - icpt) / slope, hi)
        err = 0.0
        if e > s:
            for k, t in enumerate(ts, 1):
                r = d * min(max((t - s) / (e - s), 0.0), 1.0)
                err = max(err, abs(r - (k - 1)), abs(r - k))
        return s, e, err

    def split(ts, lo, hi, sgn, texel):
        s, e, err = fit(ts, lo, hi)
        if err > tolerance:
            gaps = np.diff(ts)
            j = int(np.argmax(gaps)) + 1
            split(ts[:j], lo, hi, sgn, texel)
            split(ts[j:], lo, hi, sgn, texel)
        else:
            out.append((texel, s, e, sgn * len(ts)))

    order = np.lexsort((switch, key))
    runs = {}
    for i in order:
        runs.setdefault((key[i], cell[i]), []).append(i)
    for (texel, c), idx in sorted(runs.items()):
        group = [idx[0]]
        for i in idx[1:] + [None]:
            if i is not None and sign[i] == sign[group[-1]]:
                group.append(i)
                continue
            split([switch[j] for j in group], cell_lo[group[0]], cell_hi[group[0]], int(sign[group[0]]), texel)
            if i is not None:
                group = [i]
    return out


def test_ramps_match_a_plain_implementation_and_stay_within_tolerance():
    rng = np.random.default_rng(11)
    texels = 400
    key = np.repeat(np.arange(texels), rng.integers(1, 14, texels))
    f = len(key)
    cell = rng.integers(0, 3, f)
    cell_lo, cell_hi = cell / 3.0, (cell + 1) / 3.0
    # clustered switch times (an edge crossing the texel) with some far apart
    centre = rng.uniform(0.05, 0.95, texels)[key] * 1 / 3 + cell_lo
    frac = (centre - cell_lo) * 3 + rng.normal(0, 0.03, f) * (1 + 5 * (rng.random(f) < 0.2))
    switch = cell_lo + np.mod(frac, 1.0) / 3  # no two switches at the same phase
    sign = np.where(rng.random(f) < 0.5, -1, 1)
    for tolerance in (0.6, 1.0, 2.0):  # not 0.5: evenly spaced pairs sit exactly on it
        rkey, start, end, delta, splits = tr.make_ramps(key, switch, sign, cell, cell_lo, cell_hi, tolerance)
        o = np.lexsort((start, rkey))
        rkey, start, end, delta = rkey[o], start[o], end[o], delta[o]
        slow = sorted(_slow_ramps(key, switch, sign, cell, cell_lo, cell_hi, tolerance), key=lambda r: (r[0], r[1]))
        # the search's batches: (texel, interval) groups contiguous, switches within them unsorted
        g = np.lexsort((rng.random(f), cell, key))
        fast = tr.make_ramps(key[g], switch[g], sign[g], cell[g], cell_lo[g], cell_hi[g], tolerance, grouped=True)
        assert all(np.array_equal(x, y) for x, y in zip(fast[:4], tr.make_ramps(key, switch, sign, cell, cell_lo,
                                                                                  cell_hi, tolerance)[:4]))
        assert len(slow) == len(rkey)
        assert np.array_equal(rkey, [r[0] for r in slow]) and np.array_equal(delta, [r[3] for r in slow])
        assert np.allclose(start, [r[1] for r in slow], atol=1e-7) and np.allclose(end, [r[2] for r in slow], atol=1e-7)
        assert np.all(start <= end)
        # the ramp never leaves its interval and each texel's deltas add up to its switches
        assert np.array_equal(np.bincount(rkey, weights=delta, minlength=texels),
                              np.bincount(key, weights=sign, minlength=texels))
    assert splits > 0


def test_float32_ramp_ends_never_cover_a_sample_phase():
    lo, hi = np.array([1 / 3, 2 / 3]), np.array([2 / 3, 1.0])
    s32, e32 = tr._float32_inside(lo, hi, lo.copy(), hi.copy())
    assert np.all(s32.astype(np.float64) >= lo) and np.all(e32.astype(np.float64) <= hi)
    assert np.all(np.float32(lo) <= s32) and np.all(e32 <= np.float32(hi))


# --- bad input -----------------------------------------------------------------------------------

def _rewrite(src, dst, change):
    with zipfile.ZipFile(src) as zf:
        arrays = {name[:-4]: np.load(zf.open(name), allow_pickle=False) for name in zf.namelist()}
    meta = json.loads(str(arrays.pop("meta")[()]))
    change(meta, arrays)
    write_npz(dst, arrays, meta)
    return dst


def test_a_bake_without_the_keys_is_a_one_line_error(small_bake_path, tmp_path):
    def strip(meta, arrays):
        for k in svt.KEYS:
            arrays.pop(k)
        meta.pop("sunvis")

    path = _rewrite(small_bake_path, tmp_path / "plain.npz", strip)
    meta, arrays = read_bake(path)  # still a valid bake
    with pytest.raises(UserError) as exc:
        svt.load(meta, arrays, f"bake file {path}")
    assert "\n" not in str(exc.value) and "sun-visibility transitions" in str(exc.value)


@pytest.mark.parametrize("damage", ["partial", "offset", "order", "v0", "leaves", "dtype", "points"])
def test_damaged_keys_are_refused_on_reading(small_bake_path, tmp_path, damage):
    def change(meta, arrays):
        if damage == "partial":
            arrays.pop("sunvis_end")
        elif damage == "offset":
            arrays["sunvis_offset"][5, 5] = len(arrays["sunvis_start"])
            arrays["sunvis_count"][5, 5] = 1
        elif damage == "order":
            i = int(np.argmax(arrays["sunvis_end"] > arrays["sunvis_start"]))
            arrays["sunvis_start"][i], arrays["sunvis_end"][i] = arrays["sunvis_end"][i], arrays["sunvis_start"][i]
        elif damage == "v0":
            arrays["sunvis_v0"][0, 0] = 9
        elif damage == "leaves":
            arrays["sunvis_delta"][:] = 8
        elif damage == "dtype":
            arrays["sunvis_delta"] = arrays["sunvis_delta"].astype(np.int32)
        elif damage == "points":
            meta["sunvis"]["points"] = 0

    path = _rewrite(small_bake_path, tmp_path / f"{damage}.npz", change)
    with pytest.raises(UserError) as exc:
        read_bake(path)
    assert "\n" not in str(exc.value)


def test_cli_refuses_a_bake_with_damaged_keys(small_bake_path, tmp_path):
    def change(meta, arrays):
        arrays["sunvis_start"][0] = -0.5

    path = _rewrite(small_bake_path, tmp_path / "bad.npz", change)
    out = tmp_path / "coded.npz"
    proc = run_cli("encode", path, "--coeffs", "4", "--out", out)
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1 and not out.exists()
    assert "sunvis_start" in proc.stderr


def test_no_sun_transitions_bakes_without_the_keys(tmp_path):
    out = tmp_path / "b.npz"
    proc = run_cli("bake", "--scene", "five-cubes", "--resolution", 32, "--samples", 4, "--bounces", 0,
                   "--no-sun-transitions", "--quiet", "--out", out)
    assert proc.returncode == 0, proc.stderr
    meta, arrays = read_bake(out)
    assert meta["sun_transitions"] is False and "sunvis" not in meta and "sunvis_v0" not in arrays


def test_exact_at_samples_when_i_over_n_is_not_a_float32():
    """N = 12: i / N rounds in float32 (the file's phases and a GPU's); no ramp may cover a sample
    either way (five-cubes, 48^2, 12 shadow rays: two bytes of bits per texel)."""
    from viewer.bake import bake
    from viewer.scene import builtin_scene

    scene = builtin_scene("five-cubes")
    settings = BakeSettings(resolution=48, samples=12, shadow_rays=12, bounces=0)
    result = bake(scene, settings, progress=False)
    sv = svt.load(result.meta, result.arrays)
    assert sv.points == 12 and len(sv.start) > 50
    rays = sr.texel_rays(scene, settings)
    traced, _ = sr.traced_visibility(rays, np.arange(12) / 12, settings.yaw_deg)
    for i in range(12):
        facing = _facing(rays, i / 12, settings.yaw_deg)
        for phase in (i / 12, float(np.float32(i / 12))):
            v = svt.sun_visibility_at(sv, phase).reshape(-1)[rays.texels]
            assert np.array_equal(np.round(v * 12)[facing], np.round(traced[i] * 12)[facing])
            whole = (np.round(v.astype(np.float64) * 12) / 12).astype(np.float32)
            assert np.array_equal(v, whole), f"phase {phase!r}: a ramp covers the sample"
