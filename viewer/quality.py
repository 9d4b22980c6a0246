"""Quality against ground truth: every way of getting the light at any phase, measured.

Ground truth: the same scene and sun path baked at ``factor`` times the temporal sample rate
(default 8 x 128 = 1024 phases, at 256 x 256 texels). Its every ``factor``-th lightmap *is* the
128-sample bake (the bake is a pure function of the phase), so the methods are built from those
samples and judged at all 1024 phases, 7 of every 8 of which fall between baked samples.

Metrics, over covered texels only (dilated texels are not on any surface), in the stored
value range 0..255 (sRGB-encoded), reconstructions clipped to [0, 255] but not rounded:

* ``psnr_db``: over all truth phases; ``psnr_between_db``: only at phases between samples;
  ``psnr_wrap_db``: only over the last interval, between sample N-1 (near sunset) and the wrap
  back to sample 0 (sunrise); ``psnr_between_nowrap_db``: between samples, that interval left
  out. The wrap matters: the truth there is the sun setting, which the mirrored DCT extension
  approximates by holding sample N-1, while a periodic lerp blends sunset into sunrise;
  one interval of 128 with ~20 dB more error dominates a mean squared error;
* ``ssim``: mean SSIM (Gaussian window, sigma 1.5) of the channel mean, at 32 phases halfway
  between samples, averaged over covered texels;
* ``worst``: the phase with the lowest PSNR.

A PSNR is ``null`` in the JSON ("exact" in tables) where the error is exactly zero, such as
``nearest`` and ``lerp`` at the baked phases.

Variants with ``+sigmoid`` pass both the method and the truth through the contrast curve of
eq. 4.2 (it is part of the display, not an approximation), in the thesis's exact form
(SIGMOID_CURVE; the viewer's default is the monotone one); ``+blur`` variants use the 5x5 box
prefilter and are compared with the unblurred truth.
"""

from __future__ import annotations

import json
import math
import platform
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from scipy import ndimage

from viewer.assets import atomic_write_bytes
from viewer.codec.codecfile import decoded_coeffs, encode_bake
from viewer.codec.dct import reconstruct
from viewer.codec.sigmoid import sigmoid
from viewer.sun import hour

PHASE_CHUNK = 64  # truth phases reconstructed at once
SSIM_PHASES = 32

SIGMOID_CURVE = "thesis"  # of the +sigmoid rows (docs/quality.md was measured with it)


@dataclass
class Method:
    name: str
    family: str  # nearest, lerp, dct
    layers: int
    bytes: int
    # (truth phase indices (P,)) -> (P, T, 3) float32 values 0..255 at the covered texels
    at: Callable[[np.ndarray], np.ndarray]
    sigmoid: bool = False
    notes: str = ""


def _psnr(mse):
    """PSNR in dB for peak 255; None (JSON null) where the error is exactly zero."""
    mse = float(mse)
    return None if mse <= 0 else 10.0 * math.log10(255.0 ** 2 / mse)


def _db(value) -> str:
    return "exact" if value is None else f"{value:.2f}"


def _ssim(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    """Mean SSIM of two (H, W) float images (range 255) over ``mask``."""
    c1, c2 = (0.01 * 255) ** 2, (0.03 * 255) ** 2
    f = lambda x: ndimage.gaussian_filter(x, 1.5, mode="nearest")  # noqa: E731
    mu_a, mu_b = f(a), f(b)
    va, vb, cov = f(a * a) - mu_a ** 2, f(b * b) - mu_b ** 2, f(a * b) - mu_a * mu_b
    s = ((2 * mu_a * mu_b + c1) * (2 * cov + c2)) / ((mu_a ** 2 + mu_b ** 2 + c1) * (va + vb + c2))
    return float(s[mask].mean())


def _keyframe_method(name, family, samples_c, stride, factor, bytes_per_layer, nearest=False):
    """nearest/lerp over every ``stride``-th of the N samples, cycle wrapping periodically."""
    keys = samples_c[::stride].astype(np.float32)  # (M, T, 3)
    m = len(keys)

    def at(j):
        x = j / (factor * stride)
        if nearest:
            return keys[np.floor(x + 0.5).astype(int) % m]
        i0 = np.floor(x).astype(int) % m
        t = (x - np.floor(x)).astype(np.float32)[:, None, None]
        return keys[i0] * (1 - t) + keys[(i0 + 1) % m] * t

    return Method(name, family, m, m * bytes_per_layer, at)


def _dct_method(name, bake_meta, bake_arrays, covered, factor, keep, quant, prefilter, use_sigmoid):
    meta, arrays = encode_bake(bake_meta, bake_arrays, keep, quant, prefilter)
    stored = sum(a.nbytes for k, a in arrays.items() if k not in ("mask", "uv"))
    coeffs = decoded_coeffs(meta, arrays)  # (K, H, W, 3)
    k, h, w, c = coeffs.shape
    coeffs_c = coeffs.reshape(k, h * w, c)[:, covered].reshape(k, -1)
    n = meta["N"]

    def at(j):
        out = reconstruct(coeffs_c, j / factor, n).reshape(len(j), -1, c) + np.float32(meta["center"])
        return np.clip(out, 0, 255, out=out)

    return Method(name, "dct", keep, stored, at, sigmoid=use_sigmoid,
                  notes=f"{quant}, prefilter {prefilter}")


def build_methods(truth_meta, truth_arrays, samples: int, factor: int) -> tuple[list[Method], dict, np.ndarray]:
    truth = truth_arrays["samples"]
    h, w = truth.shape[1:3]
    mask = truth_arrays["mask"]
    covered = np.flatnonzero(mask.reshape(-1))
    base = truth[::factor]  # the N-sample bake
    assert len(base) == samples
    base_meta = dict(truth_meta, N=samples)
    base_arrays = dict(truth_arrays, samples=base, phase=truth_arrays["phase"][::factor],
                       toward_sun=truth_arrays["toward_sun"][::factor])
    base_c = base.reshape(samples, h * w, 3)[:, covered]
    layer_bytes = h * w * 3
    methods = [
        _keyframe_method(f"nearest-{samples}", "nearest", base_c, 1, factor, layer_bytes, nearest=True),
        _keyframe_method(f"lerp-{samples}", "lerp", base_c, 1, factor, layer_bytes),
        _keyframe_method(f"lerp-{samples // 4}", "lerp", base_c, 4, factor, layer_bytes),
        _keyframe_method(f"lerp-{samples // 16}", "lerp", base_c, 16, factor, layer_bytes),
    ]
    keep = 32
    for quant in ("thesis", "affine8", "float16"):
        for prefilter in ("none", "blur5"):
            for use_sigmoid in (False, True):
                name = f"dct-{keep}/{quant}" + ("+blur" if prefilter == "blur5" else "") + \
                       ("+sigmoid" if use_sigmoid else "")
                methods.append(_dct_method(name, base_meta, base_arrays, covered, factor, keep, quant,
                                           prefilter, use_sigmoid))
    for k in (8, 16, 64):
        methods.append(_dct_method(f"dct-{k}/affine8", base_meta, base_arrays, covered, factor, k, "affine8",
                                   "none", False))
    return methods, {"covered": covered, "mask": mask, "h": h, "w": w}, base_c


def evaluate(method: Method, truth: np.ndarray, geometry: dict, samples: int, factor: int) -> dict:
    covered, mask, h, w = geometry["covered"], geometry["mask"], geometry["h"], geometry["w"]
    total = len(truth)
    mse = np.empty(total)
    phases = np.arange(total) / total
    for start in range(0, total, PHASE_CHUNK):
        j = np.arange(start, min(start + PHASE_CHUNK, total))
        got = method.at(j)
        ref = truth[j].reshape(len(j), h * w, 3)[:, covered].astype(np.float32)
        if method.sigmoid:
            for row in range(len(j)):
                t = hour(phases[j[row]])
                got[row] = sigmoid(got[row] / 255.0, t, SIGMOID_CURVE) * 255.0
                ref[row] = sigmoid(ref[row] / 255.0, t, SIGMOID_CURVE) * 255.0
        mse[j] = ((got - ref) ** 2).mean(axis=(1, 2))
    between = np.arange(total) % factor != 0
    wrap = np.arange(total) > (samples - 1) * factor  # strictly after the last sample
    ssim_j = (np.linspace(0, samples - 1, SSIM_PHASES).round().astype(int) * factor + factor // 2)
    ssim_values = []
    for j in ssim_j:
        got = method.at(np.array([j]))[0]
        ref = truth[j].reshape(h * w, 3)[covered].astype(np.float32)
        if method.sigmoid:
            t = hour(phases[j])
            got = sigmoid(got / 255.0, t, SIGMOID_CURVE) * 255.0
            ref = sigmoid(ref / 255.0, t, SIGMOID_CURVE) * 255.0
        a = np.zeros(h * w, np.float32)
        b = np.zeros(h * w, np.float32)
        a[covered], b[covered] = got.mean(axis=1), ref.mean(axis=1)
        ssim_values.append(_ssim(a.reshape(h, w), b.reshape(h, w), mask))
    worst = int(np.argmax(mse))
    return {
        "name": method.name,
        "family": method.family,
        "layers": method.layers,
        "bytes": int(method.bytes),
        "bytes_per_texel": method.bytes / (h * w),
        "psnr_db": _psnr(mse.mean()),
        "psnr_between_db": _psnr(mse[between].mean()),
        "psnr_at_samples_db": _psnr(mse[~between].mean()),
        "psnr_between_nowrap_db": _psnr(mse[between & ~wrap].mean()),
        "psnr_wrap_db": _psnr(mse[wrap].mean()),
        "ssim": float(np.mean(ssim_values)),
        "worst": {"phase": float(phases[worst]), "psnr_db": _psnr(mse[worst])},
        "sigmoid": method.sigmoid,
        "notes": method.notes,
    }


def run_quality(scene_spec: str, resolution: int, samples: int, factor: int, json_path: Path | None,
                report_path: Path | None, plot_path: Path | None, progress: bool = True, log=print,
                up: str = "auto") -> dict:
    from viewer.bake import BakeSettings
    from viewer.cache import load_or_bake
    from viewer.progress import progress_bar
    from viewer.scene import load_scene

    scene = load_scene(scene_spec, up=up)
    settings = BakeSettings(resolution=resolution, samples=samples * factor)
    settings.validate()
    _, truth_meta, truth_arrays = load_or_bake(scene, settings, progress=progress, log=log)
    methods, geometry, _ = build_methods(truth_meta, truth_arrays, samples, factor)
    results = []
    with progress_bar(len(methods), "quality", progress, unit="method") as bar:
        for method in methods:
            results.append(evaluate(method, truth_arrays["samples"], geometry, samples, factor))
            bar.update(1)
    report = {
        "truth": {"scene": scene.name, "resolution": resolution, "samples": samples, "factor": factor,
                  "phases": samples * factor, "covered_texels": int(len(geometry["covered"])),
                  "value_range": [0, 255], "encoding": truth_meta["encoding"],
                  "bake": {k: truth_meta[k] for k in ("shadow_rays", "sky_rays", "yaw_deg")}},
        "methods": results,
        "command": f"dynlight quality --scene {scene_spec} --resolution {resolution} --samples {samples} "
                   f"--factor {factor}",
        "python": platform.python_version(),
    }
    print(format_table(results))
    if json_path:
        atomic_write_bytes(json_path, json.dumps(report, indent=2, allow_nan=False).encode())
        log(f"quality: wrote {json_path}")
    if plot_path:
        write_plot(results, plot_path, resolution)
        log(f"quality: wrote {plot_path}")
    if report_path:
        atomic_write_bytes(report_path, format_markdown(report, plot_path, report_path).encode())
        log(f"quality: wrote {report_path}")
    return report


def format_table(results: list[dict]) -> str:
    head = (f"{'method':<28} {'layers':>6} {'MiB@1024':>9} {'PSNR':>7} {'between':>8} {'no-wrap':>8} {'wrap':>7} "
            f"{'SSIM':>7} {'worst (phase)':>15}")
    lines = [head, "-" * len(head)]
    for r in results:
        mib = r["bytes_per_texel"] * 1024 * 1024 / 2 ** 20
        lines.append(f"{r['name']:<28} {r['layers']:>6} {mib:>9.1f} {_db(r['psnr_db']):>7} {_db(r['psnr_between_db']):>8} "
                     f"{_db(r['psnr_between_nowrap_db']):>8} {_db(r['psnr_wrap_db']):>7} {r['ssim']:>7.4f} "
                     f"{_db(r['worst']['psnr_db']):>7} ({r['worst']['phase']:.3f})")
    return "\n".join(lines)


def write_plot(results: list[dict], path: Path, resolution: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from viewer.assets import atomic_path

    colours = {"nearest": "tab:gray", "lerp": "tab:blue", "dct": "tab:red"}
    fig, axes = plt.subplots(1, 2, figsize=(15, 6.5), dpi=100)
    panels = [("psnr_between_db", "PSNR between baked samples (dB)"),
              ("psnr_between_nowrap_db", "PSNR between samples, wrap interval left out (dB)")]
    for ax, (key, label) in zip(axes, panels):
        for r in (r for r in results if r[key] is not None):
            mib = r["bytes_per_texel"] * 1024 * 1024 / 2 ** 20
            marker = "s" if r["family"] != "dct" else ("^" if "thesis" in r["name"] else "o")
            face = "none" if r["sigmoid"] else colours[r["family"]]
            ax.scatter(mib, r[key], marker=marker, s=50, edgecolors=colours[r["family"]], facecolors=face)
            ax.annotate(r["name"], (mib, r[key]), fontsize=7, xytext=(4, 2), textcoords="offset points")
        ax.set_xscale("log")
        ax.set_xlabel("memory for a 1024 x 1024 lightmap (MiB, log scale)")
        ax.set_ylabel(label)
        ax.grid(True, which="both", alpha=0.3)
    fig.suptitle(f"Rate-distortion against an 8x denser ground truth ({resolution} x {resolution} texels); "
                 "hollow markers: +sigmoid, triangles: thesis quantizer")
    fig.tight_layout()
    with atomic_path(Path(path)) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


def format_markdown(report: dict, plot_path: Path | None, report_path: Path) -> str:
    t = report["truth"]
    lines = [
        "# Quality against ground truth",
        "",
        "Generated by `dynlight quality`; regenerate with:",
        "",
        "```sh",
        f"{report['command']} --json docs/quality.json --report docs/quality.md --plot docs/quality.png",
        "```",
        "",
        f"Ground truth: `{t['scene']}` baked at {t['phases']} phases ({t['factor']} x the {t['samples']} samples), "
        f"{t['resolution']} x {t['resolution']} texels ({t['covered_texels']:,} covered), values 0..255 "
        f"({t['encoding']}). Every method is built from the {t['samples']}-sample bake (every {t['factor']}th "
        "truth lightmap) and judged at all truth phases. Metrics are over covered texels; `between` counts only "
        "phases between baked samples, `wrap` only the last interval (sunset back to sunrise), SSIM is the mean "
        "over 32 phases halfway between samples. `+sigmoid` rows compare method and truth both passed through "
        f"eq. 4.2 (its {SIGMOID_CURVE} curve); `+blur` rows use the 5x5 box prefilter against the unblurred truth. Memory is for the "
        "default 1024 x 1024 atlas.",
        "",
        "| method | layers | MiB @1024 | PSNR dB | between dB | between, no wrap dB | wrap dB | SSIM | worst dB (phase) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in report["methods"]:
        mib = r["bytes_per_texel"] * 1024 * 1024 / 2 ** 20
        lines.append(f"| {r['name']} | {r['layers']} | {mib:.1f} | {_db(r['psnr_db'])} | {_db(r['psnr_between_db'])} | "
                     f"{_db(r['psnr_between_nowrap_db'])} | {_db(r['psnr_wrap_db'])} | {r['ssim']:.4f} | {_db(r['worst']['psnr_db'])} "
                     f"({r['worst']['phase']:.3f}) |")
    if plot_path:
        rel = Path(plot_path).resolve()
        try:
            rel = rel.relative_to(Path(report_path).resolve().parent)
        except ValueError:
            pass
        lines += ["", f"![PSNR between samples against memory]({rel.as_posix()})"]
    return "\n".join(lines) + "\n"
