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


# Tolerances, in codes of 255. Measured on Mesa llvmpipe against the committed images: mean 0.000,
# 99.5th percentile 0, maximum 2 (gpu-idct/fast; 0 for the others). Another driver may rasterize
# silhouettes and shadow edges a pixel apart, so the maximum is taken away from edges (pixels whose
# 3x3 neighbourhood in the golden image spans more than EDGE_RANGE codes, about 7% of each image);
# there a wrong colour on even a handful of pixels fails, which the mean and the percentile let by.
MEAN_MAX = 1.0
P995_MAX = 8
MASKED_MAX = 12
EDGE_RANGE = 24


def edge_mask(golden: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels near an edge of the golden image (excluded from the maximum)."""
    from scipy import ndimage

    spread = ndimage.maximum_filter(golden, size=(3, 3, 1)) - ndimage.minimum_filter(golden, size=(3, 3, 1))
    return spread.max(axis=2) > EDGE_RANGE


def golden_failures(got: np.ndarray, golden: np.ndarray) -> list[str]:
    """What is wrong with ``got`` against ``golden`` ((H, W, 3) uint8 each); empty when it matches."""
    got, golden = got.astype(np.int16), golden.astype(np.int16)
    if got.shape != golden.shape:
        return [f"shape {got.shape} != {golden.shape}"]
    diff = np.abs(got - golden)
    flat = diff.max(axis=2)[~edge_mask(golden)]
    failures = []
    if diff.mean() > MEAN_MAX:
        failures.append(f"mean difference {diff.mean():.2f}/255 > {MEAN_MAX}")
    if np.percentile(diff, 99.5) > P995_MAX:
        failures.append(f"99.5th percentile {np.percentile(diff, 99.5)}/255 > {P995_MAX}")
    if flat.max() > MASKED_MAX:
        failures.append(f"maximum away from edges {flat.max()}/255 > {MASKED_MAX} "
                        f"({int((flat > MASKED_MAX).sum())} pixels)")
    return failures


@pytest.mark.parametrize("name", [c[0] for c in CASES])
def test_matches_golden_image(rendered, name):
    golden = np.asarray(Image.open(HERE / name))
    failures = golden_failures(rendered[name], golden)
    assert not failures, f"{name}: " + "; ".join(failures)


def test_a_wrong_colour_on_a_few_pixels_fails():
    """The tolerance's own check: 256 pixels of a wrong colour (red 40 codes too high) in a flat area,
    what a shader broken in one corner of the scene gives, pass the mean and the percentile but not
    the maximum."""
    from scipy import ndimage

    golden = np.asarray(Image.open(HERE / CASES[0][0]))
    assert not golden_failures(golden.copy(), golden)
    inside = ndimage.binary_erosion(~edge_mask(golden), np.ones((16, 16), bool))  # a 16x16 patch fits here
    y, x = np.argwhere(inside)[0]
    broken = golden.copy()
    red = broken[y - 7:y + 9, x - 7:x + 9, 0]
    red[...] = (red.astype(np.int16) + 40).clip(0, 255)
    diff = np.abs(broken.astype(np.int16) - golden)
    assert diff.mean() <= MEAN_MAX and np.percentile(diff, 99.5) <= P995_MAX  # the old tolerance lets it by
    failures = golden_failures(broken, golden)
    assert len(failures) == 1 and "maximum away from edges" in failures[0], failures
