"""Amortized rebuilds: the schedule, and the mixed keyframes against an exact rebuild per frame."""

from __future__ import annotations

import numpy as np
import pytest

from viewer.bake.bakefile import read_bake
from viewer.codec.codecfile import decoded_coeffs, encode_bake
from viewer.render.keyframes import KeyframeSchedule
from viewer.render.modes.cpu_idct import rebuild, rebuild_codes, to_texels
from tests.conftest import run_cli


class Simulated:
    """What cpu-idct does with its keyframe textures, with numpy arrays instead."""

    def __init__(self, coeffs_flat, n, h, center):
        self.c, self.n, self.h, self.center = coeffs_flat, n, h, center
        self.row = coeffs_flat.shape[1] // h
        self.schedule = KeyframeSchedule(n, h)
        self.slots = [np.full(coeffs_flat.shape[1], np.nan, np.float32) for _ in self.schedule.slots]
        self.rows_rebuilt = []

    def frame(self, phase):
        plan = self.schedule.plan(phase)
        rows = 0
        for slot, p, r0, r1 in plan.work:
            a, b = r0 * self.row, r1 * self.row
            texels = to_texels(rebuild_codes(self.c[:, a:b], p, self.n, self.center))  # stored as RGBA8
            self.slots[slot][a:b] = texels[:, :3].reshape(-1) / np.float32(255)
            rows += r1 - r0
        self.rows_rebuilt.append(rows)
        return self.slots[plan.slot0] * (1 - plan.mix) + self.slots[plan.slot1] * plan.mix, plan


@pytest.fixture(scope="module")
def realistic(tmp_path_factory):
    """128 samples and K = 32, as the viewer's defaults, on a small atlas."""
    out = tmp_path_factory.mktemp("kf") / "b.npz"
    assert run_cli("bake", "--resolution", "32", "--samples", "128", "--sky-rays", "8", "--quiet",
                   "--out", out).returncode == 0
    meta, arrays = read_bake(out)
    cmeta, carrays = encode_bake(meta, arrays, 32, "affine8")
    c = decoded_coeffs(cmeta, carrays)
    return arrays, cmeta, c.reshape(32, -1)


def test_mixed_keyframes_stay_within_the_codec_error(realistic):
    arrays, meta, c = realistic
    n, h = meta["N"], meta["H"]
    mask = np.repeat(arrays["mask"].reshape(-1), 3)
    # the codec's own error: rebuild at the baked phases against the baked samples
    exact_at_samples = np.stack([rebuild(c, i / n, n, meta["center"]) for i in range(n)]) * 255
    codec_error = np.abs(exact_at_samples - arrays["samples"].reshape(n, -1))[:, mask]
    sim = Simulated(c, n, h, meta["center"])
    fps, cycle_s = 30.0, 64.0
    phase, worst, errors = 0.9, 0.0, []
    for i in range(int(fps * cycle_s * 0.2)):  # a fifth of a cycle, across the wrap
        shown, plan = sim.frame(phase)
        if i > 0:
            assert plan.synchronous_rows == 0, i  # the budget keeps ahead of the sun: no stalls
        exact = rebuild(c, phase, n, meta["center"])
        err = np.abs(shown - exact)[mask] * 255
        assert np.isfinite(err).all(), "a frame showed rows that were never rebuilt"
        worst = max(worst, float(err.max()))
        errors.append(float(err.mean()))
        phase = (phase + 1 / fps / cycle_s) % 1.0
    print(f"mixed RGBA8 keyframes vs exact: worst {worst:.2f} codes, mean {np.mean(errors):.3f}; codec: "
          f"mean {codec_error.mean():.3f}, p99 {np.percentile(codec_error, 99):.2f}")
    assert worst <= np.percentile(codec_error, 99), (worst, np.percentile(codec_error, 99))
    # rounding to 8 bits adds a quarter of a code on average, the mix a little more
    assert np.mean(errors) <= 0.5 * codec_error.mean(), (np.mean(errors), codec_error.mean())
    # amortized: after the first frame only a fraction of the lightmap is rebuilt per frame
    assert 2 * h <= sim.rows_rebuilt[0] <= 3 * h  # the two on screen at once, then a start on the next
    assert max(sim.rows_rebuilt[1:]) < h / 2
    assert np.mean(sim.rows_rebuilt[1:]) < h / 5


HALF_CODE = 0.5 / 255 + 1e-6  # the keyframes are rounded to 8 bits


def test_exact_at_keyframes_and_rebuilt_on_jumps():
    c = np.random.default_rng(0).normal(size=(8, 16 * 4 * 3)).astype(np.float32)
    sim = Simulated(c, 32, 16, 128.0)
    spacing = sim.schedule.spacing
    shown, plan = sim.frame(5 * spacing)
    assert plan.mix == 0.0 and plan.synchronous_rows == 32
    assert np.allclose(shown, rebuild(c, 5 * spacing, 32, 128.0), rtol=0, atol=HALF_CODE)
    shown, plan = sim.frame(0.61)  # a jump: both keyframes rebuilt at once
    assert plan.synchronous_rows == 32
    assert np.allclose(shown, (1 - plan.mix) * rebuild(c, np.floor(0.61 / spacing) * spacing, 32, 128.0)
                       + plan.mix * rebuild(c, (np.floor(0.61 / spacing) + 1) * spacing, 32, 128.0), rtol=0, atol=HALF_CODE)
    # the last interval mixes toward phase 1.0, i.e. the DCT's mirrored continuation
    shown, plan = sim.frame(1.0 - spacing / 2)
    assert np.allclose(shown, 0.5 * rebuild(c, 1 - spacing, 32, 128.0) + 0.5 * rebuild(c, 1.0, 32, 128.0), rtol=0, atol=HALF_CODE)


def test_invalidate_forgets_keyframes():
    s = KeyframeSchedule(16, 8)
    s.plan(0.2)
    s.invalidate()
    assert s.plan(0.2).synchronous_rows == 16


def test_keyframe_texels_are_clipped_and_rounded():
    codes = np.array([-51.0, 0.0, 0.4, 0.6, 127.5, 254.4, 255.0, 331.5, 7.0], np.float32)
    texels = to_texels(codes)
    assert texels.dtype == np.uint8 and texels.shape == (3, 4)
    assert texels[:, :3].reshape(-1).tolist() == [0, 0, 0, 1, 128, 254, 255, 255, 7]
    assert (texels[:, 3] == 255).all()


def _run_schedule(schedule, phase, steps):
    """Plans for phases advancing by ``steps``; returns (synchronous rows, rows) per frame."""
    sync, rows = [], []
    for step in steps:
        plan = schedule.plan(phase)
        sync.append(plan.synchronous_rows)
        rows.append(sum(r1 - r0 for _, _, r0, r1 in plan.work))
        phase = (phase + step) % 1.0
    return sync, rows


# (fps, speed): every one where the sun takes more than a frame to pass a keyframe (at 16x and 20 fps
# it passes 1.6 a frame: every frame then rebuilds in full, with or without a budget)
@pytest.mark.parametrize("fps,speed", [(f, v) for v in (1, 4, 16) for f in (20, 37, 60, 144) if v / f / 64 < 1 / 128])
def test_the_budget_never_stalls_across_the_wrap(fps, speed):
    # the viewer's size (128 samples, 1024 rows); from just before the wrap, for a while after it
    step = speed / fps / 64.0
    frames = int(0.05 / step) + 30
    for start in (0.97, 1 - 1 / 128 - step / 2, 0.5):
        sync, rows = _run_schedule(KeyframeSchedule(128, 1024), start, [step] * frames)
        # frame 0 rebuilds the two on screen; it cannot know the speed yet, so a start just before
        # a keyframe may rebuild once more in frame 1; after that, never
        assert sum(sync[2:]) == 0, (start, [i for i, s in enumerate(sync) if s][:3])
        steady = 1024 * speed / fps / 0.5  # rows per frame that keep exactly one keyframe per 500 ms / speed
        assert np.mean(rows[10:]) < 1.5 * steady + 8, (np.mean(rows[10:]), steady)


def test_the_budget_keeps_up_with_a_speed_up_and_ignores_jumps():
    s = KeyframeSchedule(128, 1024)
    slow, fast = 1 / 60 / 64, 16 / 60 / 64
    sync, _ = _run_schedule(s, 0.3, [slow] * 120 + [fast] * 240)  # the + key pressed at 16x at once
    assert sum(sync[1:]) == 0, [i for i, x in enumerate(sync) if x][:3]
    # a jump forward (another mode ran meanwhile) is not motion: the speed estimate stays put
    s = KeyframeSchedule(128, 1024)
    _run_schedule(s, 0.3, [slow] * 60)
    before = s.speed
    s.plan(s.last_phase + 0.1)  # 12.8 keyframes on: a jump
    assert s.speed == before and s.last_step < 2 * slow
    # nor is the first frame's long step after a start (compiles, full rebuilds) for long
    s = KeyframeSchedule(128, 1024)
    _, rows = _run_schedule(s, 0.3, [0.3 / 64] + [slow] * 30)
    assert max(rows[4:]) <= 1024 * 1.1 * slow * 128 + 9
