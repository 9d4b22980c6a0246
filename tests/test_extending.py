"""A new kind of light or render mode is one class plus its registration, picked up everywhere it
should be (docs/extending.md; the scene formats' and codecs' own throwaway ones are in
tests/scene/test_formats.py and tests/cli/test_types.py)."""

from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np
import pytest

from viewer.errors import UserError
from viewer.light import LIGHT_KINDS, SunLight, light_from_meta


@dataclass(frozen=True)
class _Moon(SunLight):
    kind = "throwaway-moon"


def test_a_new_light_kind_is_one_class_and_its_registration(monkeypatch):
    moon = _Moon(yaw_deg=210.0, sun_rgb=(0.01, 0.01, 0.02))
    meta = json.loads(json.dumps(moon.file_meta()))
    with pytest.raises(UserError, match="light is of kind 'throwaway-moon'"):
        light_from_meta(meta)  # not registered yet: one line, not a sun in its place
    monkeypatch.setitem(LIGHT_KINDS, _Moon.kind, _Moon)
    back = light_from_meta(meta)
    assert type(back) is _Moon and back == moon
    assert back.identity() != SunLight(yaw_deg=210.0, sun_rgb=(0.01, 0.01, 0.02)).identity()
    assert "kind" not in SunLight().to_meta()  # the sun's files stay as they were


def test_every_bake_file_so_far_reads_as_the_sun(small_bake):
    meta, _ = small_bake
    assert type(light_from_meta(meta)) is SunLight


def test_a_new_render_mode_is_one_class_and_its_registration(renderer, ctx):
    from tests.render.test_modes import shot
    from viewer.cli import types
    from viewer.render import modes
    from viewer.render.modes.base import MODES, register
    from viewer.render.modes.lerp import LerpMode

    class Mirror(LerpMode):  # lerp under another name, without a key, asking for the pca encoding
        name = "throwaway-mirror"
        hotkey = None

        @classmethod
        def encodings(cls, data):
            return (("pca", {}),)

    register(Mirror)
    try:
        assert "throwaway-mirror" in modes.shot_modes()
        assert "throwaway-mirror" in modes.contact_modes() and "throwaway-mirror" in modes.benchmarked_modes()
        assert "throwaway-mirror" not in modes.mode_order()  # no number key
        assert modes.encodings_of(["throwaway-mirror", "lerp"], renderer.data) == [("pca", {})]
        assert types.mode("throwaway-mirror") == "throwaway-mirror"
        with pytest.raises(ValueError, match="taken"):
            register(Mirror)
        a, _ = shot(renderer, "throwaway-mirror", ctx, phase=0.3)
        b, _ = shot(renderer, "lerp", ctx, phase=0.3)
        assert np.array_equal(a, b)
    finally:
        MODES.pop(Mirror.name, None)
        renderer._modes.pop(Mirror.name, None)
