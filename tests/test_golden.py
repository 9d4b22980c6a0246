"""Golden images, compared with a tolerance; `python tests/golden/regenerate.py` rewrites them."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from tests.conftest import SMALL_RESOLUTION, SMALL_SAMPLES, make_current
from tests.golden.regenerate import BAKE_ARGS, CASES, HERE, render_cases


def test_golden_bake_settings_match_the_small_bake():
    assert BAKE_ARGS[-4:] == ["--resolution", str(SMALL_RESOLUTION), "--samples", str(SMALL_SAMPLES)]


@pytest.fixture(scope="module")
def rendered(small_bake_path, gl_context):
    make_current(gl_context)
    return render_cases(small_bake_path, gl_context)


@pytest.mark.parametrize("name", [c[0] for c in CASES])
def test_matches_golden_image(rendered, name):
    golden = np.asarray(Image.open(HERE / name)).astype(np.int16)
    got = rendered[name].astype(np.int16)
    assert got.shape == golden.shape
    diff = np.abs(got - golden)
    assert diff.mean() <= 1.0, f"{name}: mean difference {diff.mean():.2f}/255"
    assert np.percentile(diff, 99.5) <= 8, f"{name}: 99.5th percentile {np.percentile(diff, 99.5)}/255"
