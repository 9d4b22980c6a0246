"""V_sun kept up to date texel by texel (viewer/render/visibility.py, mode `sunvis`): at every texel
and phase, whatever path the phases take, the reference transitions.sun_visibility_at rounded to
the track's 8-bit codes."""

from __future__ import annotations

import numpy as np
import pytest

from viewer.signal import transitions
from viewer.render.visibility import VisibilityTrack, visibility_levels


@pytest.fixture(scope="module")
def sunvis(small_bake):
    meta, arrays = small_bake
    return transitions.load(meta, arrays), int(arrays["samples"].shape[0])


def _check(track, sv, phase):
    rows_before = track.image.copy().reshape(track.shape)
    row0, row1 = track.at(phase)
    want = np.rint(transitions.sun_visibility_at(sv, phase).astype(np.float64) * track.levels)
    got = track.image.reshape(track.shape).astype(np.float64)
    assert np.abs(got - want).max() <= 1, (phase, np.abs(got - want).max())  # a code at a rounding tie
    assert (np.abs(got - want) > 0).mean() < 1e-3
    outside = np.ones(track.shape[0], bool)
    outside[row0:row1] = False
    assert np.array_equal(rows_before[outside], got[outside].astype(np.uint8)), "a row changed outside the range"


def test_levels_keep_every_sample_value_whole():
    assert visibility_levels(8) == 248 and visibility_levels(16) == 240 and visibility_levels(1) == 255
    assert visibility_levels(300) == 255
    for m in (1, 3, 8, 16, 64, 255):
        assert visibility_levels(m) % m == 0 and visibility_levels(m) <= 255


def test_a_moving_sun_a_jump_a_step_back_and_the_wrap(sunvis):
    sv, n = sunvis
    track = VisibilityTrack(sv, n)
    forward = list(0.2 + np.arange(60) / (n * 7.0))  # over 8 samples, 7 frames each
    path = forward + [0.71, 0.7, 0.69] + list(1.0 - np.arange(12)[::-1] / (n * 4.0)) + [0.0, 0.3 / n, 1.2 / n, 1.0]
    moved = 0
    for p in path:
        before = track.image.copy()
        _check(track, sv, float(p))
        moved += int(np.any(before != track.image))
    assert moved > len(forward) // 2  # the light did move along the path


def test_most_frames_touch_few_rows(sunvis):
    """A frame rewrites the rows of its interval's moving texels, not the atlas (on this 128^2 bake the
    moving texels of an interval are spread, so only ask for less than the whole)."""
    sv, n = sunvis
    track = VisibilityTrack(sv, n)
    track.at(0.3)
    spans = [np.subtract(*track.at(0.3 + k / (n * 11.0))[::-1]) for k in range(1, 30)]
    assert np.median(spans) < sv.v0.shape[0]
    moving = [len(t) for t in track.active_texels]
    assert max(moving) < 0.5 * sv.v0.size and sum(moving) > 0


def _handmade(start, end, delta, v0=0, points=8):
    """One texel (1 x 1 atlas) with the given ramps."""
    sv = transitions.SunVis(points=points, v0=np.array([[v0]], np.uint8), offset=np.zeros((1, 1), np.int32),
                            count=np.array([[len(start)]], np.int32), start=np.asarray(start, np.float32),
                            end=np.asarray(end, np.float32), delta=np.asarray(delta, np.int8))
    return sv


@pytest.mark.parametrize("ramps", [
    ([0.25], [0.25], [8]),  # a step exactly on a sample (N = 4)
    ([0.30, 0.40], [0.35, 0.50], [5, 3]),  # the second ends exactly on a sample
    ([0.51, 0.52, 0.70], [0.55, 0.53, 0.74], [6, -2, -4]),  # overlapping ramps of both signs
    ([np.nextafter(np.float32(0.5), np.float32(0))], [np.float32(0.5)], [8]),  # a hair before a sample
])
def test_edge_cases_of_ramps(ramps):
    start, end, delta = ramps
    sv = _handmade(start, end, delta)
    track = VisibilityTrack(sv, 4)
    phases = sorted({0.0, 1.0, *np.linspace(0, 1, 97), *start, *end, *(np.asarray(start) - 1e-7),
                     *(np.asarray(end) + 1e-7)})
    phases = [float(np.clip(p, 0, 1)) for p in phases]
    for path in (phases, phases[::-1], phases[::3] + phases[1::3]):
        for p in path:
            track.at(p)
            want = np.rint(transitions.sun_visibility_at(sv, p).astype(np.float64) * track.levels)
            assert abs(float(track.image[0]) - float(want[0, 0])) <= 1e-9, (p, track.image[0], want)


def test_bad_phase():
    track = VisibilityTrack(_handmade([0.3], [0.31], [8]), 4)
    with pytest.raises(ValueError):
        track.at(1.5)


@pytest.mark.parametrize("n", [3, 7, 10, 128])
def test_ramps_that_end_and_start_on_samples_of_any_count(n):
    """Ramps whose ends are a sample phase in float32 (above or below it in float64) and steps on a
    sample: at the samples themselves and a hair either side, the reference's value."""
    k = np.arange(1, n)
    edge = (k / n).astype(np.float32)
    start = np.concatenate([edge - np.float32(0.3 / n), edge, edge])
    end = np.concatenate([edge, edge + np.float32(0.3 / n), edge])
    order = np.argsort(start, kind="stable")
    delta = np.tile(np.array([1, -1, 1], np.int8), len(start))[:len(start)]
    sv = _handmade(start[order], end[order], delta[order], v0=4, points=8)
    track = VisibilityTrack(sv, n)
    phases = sorted({float(p) for p in np.concatenate([k / n, edge, np.nextafter(edge, 0), np.nextafter(edge, 1),
                                                         (k + 0.5) / n, [0.0, 1.0]])})
    for path in (phases, phases[::-1]):
        for p in path:
            p = float(np.clip(p, 0, 1))
            track.at(p)
            want = np.rint(transitions.sun_visibility_at(sv, p).astype(np.float64) * track.levels)
            assert float(track.image[0]) == float(want[0, 0]), (n, p, track.image[0], want)


def test_the_track_built_in_chunks_is_the_track_built_at_once(sunvis, monkeypatch):
    """The (texel, ramp) pairs are sorted into intervals a chunk at a time (to bound the build's
    scratch memory): with chunks of a few hundred pairs the tables, and V along a path, are those
    built in one chunk."""
    from viewer.render import visibility

    sv, n = sunvis
    whole = VisibilityTrack(sv, n)
    monkeypatch.setattr(visibility, "CHUNK_PAIRS", 333)
    assert len(whole.texel) > 20 * 333
    chunked = VisibilityTrack(sv, n)
    for key in ("texel", "start", "end", "delta", "done_from"):
        assert np.array_equal(getattr(whole, key), getattr(chunked, key)), key
    for key in ("active", "active_texels", "finished"):
        a, b = getattr(whole, key), getattr(chunked, key)
        assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b)), key
    assert sum(len(a) for a in chunked.active) > 0
    for p in (0.3, 0.3 + 0.4 / n, 0.8, 0.1):
        whole.at(p)
        chunked.at(p)
        assert np.array_equal(whole.image, chunked.image)
