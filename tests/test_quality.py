"""A small quality run: report shape (docs/formats.md) and orderings that only hold if the methods are right."""

import json

import pytest

from tests.conftest import run_cli


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("quality")
    out = tmp / "q.json"
    proc = run_cli("quality", "--resolution", "48", "--samples", "64", "--factor", "4", "--quiet",
                   "--json", out, "--report", tmp / "q.md", "--plot", tmp / "q.png",
                   env={"DYNLIGHT_CACHE_DIR": str(tmp / "cache")})
    assert proc.returncode == 0, proc.stderr
    assert (tmp / "q.png").stat().st_size > 10000
    assert "| lerp-64 |" in (tmp / "q.md").read_text()
    assert "| worst, no wrap dB (phase) | ringing % |" in (tmp / "q.md").read_text()
    return {m["name"]: m for m in json.loads(out.read_text())["methods"]} | {"_raw": json.loads(out.read_text())}


def test_report_follows_the_spec(report):
    raw = report["_raw"]
    assert raw["truth"]["phases"] == 256
    for m in raw["methods"]:
        for key in ("name", "layers", "bytes", "psnr_db", "psnr_between_db"):
            assert key in m
    names = [m["name"] for m in raw["methods"]]
    for expected in ("nearest-64", "lerp-64", "lerp-16", "lerp-4", "dct-32/thesis", "dct-32/affine8",
                     "dct-32/float16", "dct-32/affine8+blur+sigmoid", "dct-8/affine8", "dct-64/affine8"):
        assert expected in names


def test_orderings(report):
    # at the baked phases nearest and lerp are the samples themselves
    assert report["nearest-64"]["psnr_at_samples_db"] is None  # exact: JSON null
    assert report["lerp-64"]["psnr_at_samples_db"] is None
    assert report["lerp-64"]["psnr_between_nowrap_db"] > report["nearest-64"]["psnr_between_nowrap_db"]
    assert report["lerp-64"]["psnr_between_nowrap_db"] > report["lerp-16"]["psnr_between_nowrap_db"] > \
        report["lerp-4"]["psnr_between_nowrap_db"]
    # more coefficients, better; a better quantizer, better; same memory as lerp-16 but better
    assert report["dct-64/affine8"]["psnr_db"] > report["dct-32/affine8"]["psnr_db"] > report["dct-8/affine8"]["psnr_db"]
    assert report["dct-32/affine8"]["psnr_db"] > report["dct-32/thesis"]["psnr_db"] + 2
    assert report["dct-16/affine8"]["bytes"] == pytest.approx(report["lerp-16"]["bytes"], rel=0.01)
    assert report["dct-16/affine8"]["psnr_between_nowrap_db"] > report["lerp-16"]["psnr_between_nowrap_db"]
    assert report["dct-32/float16"]["bytes"] == 2 * (report["dct-32/affine8"]["bytes"] - 2 * 32 * 3 * 4)  # minus scale and offset
    # across the wrap a periodic lerp blends sunset into sunrise; the mirrored DCT does not
    assert report["lerp-64"]["psnr_wrap_db"] + 10 < report["dct-32/float16"]["psnr_wrap_db"]


def test_the_new_columns_worst_outside_the_wrap_and_ringing(report):
    raw = report["_raw"]
    wrap_start = (64 - 1) / 64
    for m in raw["methods"]:
        assert m["worst_nowrap"]["phase"] <= wrap_start and 0.0 <= m["ringing_share"] <= 1.0
        assert m["worst_nowrap"]["psnr_db"] is None or m["worst"]["psnr_db"] <= m["worst_nowrap"]["psnr_db"]
    # lerp's worst phase is its periodic blend across the wrap; outside the wrap it does far better
    assert report["lerp-64"]["worst"]["phase"] > wrap_start
    assert report["lerp-64"]["worst_nowrap"]["psnr_db"] > report["lerp-64"]["worst"]["psnr_db"] + 10
    # interpolating between two samples never leaves their range; a truncated cosine series does
    assert report["nearest-64"]["ringing_share"] == 0.0 and report["lerp-64"]["ringing_share"] == 0.0
    assert report["dct-8/affine8"]["ringing_share"] > report["dct-32/affine8"]["ringing_share"] > 0.0
    assert report["dct-32/thesis"]["ringing_share"] > report["dct-32/affine8"]["ringing_share"]


def test_bad_quality_arguments():
    proc = run_cli("quality", "--samples", "50")
    assert proc.returncode == 2 and "multiple of 16" in proc.stderr
