"""Quality against ground truth: every temporal codec's rebuild at any phase, measured.

Ground truth: the same scene and sun path baked at ``factor`` times the temporal sample rate
(default 8 x 128 = 1024 phases, at 256 x 256 texels). Its every ``factor``-th lightmap *is* the
128-sample bake (the bake is a pure function of the phase), so the methods are built from those
samples and judged at all 1024 phases, 7 of every 8 of which fall between baked samples.

Every method is a row of a codec in the registry (viewer/codec/registry.py; each codec lists its
rows, ``report_rows``): the codec encodes the N-sample bake exactly as ``dynlight encode --codec``
does, and its Python reference decode (``Decoded.expand``, restricted to the covered texels) gives
the light at each truth phase. There is one evaluation path for every codec.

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
* ``worst``: the phase with the lowest PSNR; ``worst_nowrap``: the same with the wrap interval
  left out (the truth phases strictly after sample N-1);
* ``ringing_share``: the share of covered texels, over the phases between samples with the wrap
  interval left out, whose rebuilt value (any channel) leaves the range [min, max] of the two
  truth samples around its phase (the baked samples i and i + 1 of its interval) by more than
  RINGING_CODES (4) codes: the overshoot of a truncated series at a step (Gibbs), which no
  interpolation between the two samples shows (``nearest`` and ``lerp`` over every sample: 0).
  A method made of fewer keyframes than samples (``lerp-N/4``) interpolates across several
  samples, so its value also leaves that range where the light is not linear over them.

A PSNR is ``null`` in the JSON ("exact" in tables) where the error is exactly zero, such as
``nearest`` and ``lerp`` at the baked phases.

Variants with ``+sigmoid`` pass both the method and the truth (the two samples of the ringing
range too) through the contrast curve of eq. 4.2 (it is part of the display, not an
approximation), in the thesis's exact form (SIGMOID_CURVE; the viewer's default is the monotone
one); ``+blur`` variants use the 5x5 box prefilter and are compared with the unblurred truth.
"""

from __future__ import annotations

import json
import math
import platform
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy import ndimage

from viewer.assets import atomic_write_bytes
from viewer.codec.base import Decoded
from viewer.codec.codecfile import encode
from viewer.codec.registry import CODECS
from viewer.codec.sigmoid import sigmoid
from viewer.constants import RINGING_CODES
from viewer.errors import UserError
from viewer.light import hour

PHASE_CHUNK = 64  # truth phases reconstructed at once
SSIM_PHASES = 32

SIGMOID_CURVE = "thesis"  # of the +sigmoid rows (docs/quality.md was measured with it)


@dataclass
class Method:
    name: str
    family: str  # the codec's name: nearest, lerp, dct, ...
    layers: int
    bytes: int
    decoded: Decoded  # the codec's reference decode over the covered texels
    sigmoid: bool = False
    notes: str = ""
    bytes_1024: int | None = None  # what the encoding takes for a 1024 x 1024 atlas (None: bytes scaled)

    def at(self, phase: np.ndarray) -> np.ndarray:
        """(P,) phases in [0, 1) -> (P, T, 3) float32 values 0..255 at the covered texels."""
        return self.decoded.expand(np.asarray(phase, dtype=np.float64))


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


def ringing_texels(got: np.ndarray, before: np.ndarray, after: np.ndarray, codes: float = RINGING_CODES) -> np.ndarray:
    """Texels that ring: (P, T, 3) rebuilt values and the (P, T, 3) truth samples before and after
    each phase -> (P,) counts of texels with a channel more than ``codes`` below the smaller of the
    two samples or above the larger."""
    lo = np.minimum(before, after) - np.float32(codes)
    hi = np.maximum(before, after) + np.float32(codes)
    out = (got < lo) | (got > hi)
    return (out[..., 0] | out[..., 1] | out[..., 2]).sum(axis=-1)


def method_from_row(codec, row, bake_meta, bake_arrays, covered) -> Method:
    """A report row of ``codec``: the bake encoded as `dynlight encode --codec` does, decoded."""
    meta, arrays = encode(codec.name, bake_meta, bake_arrays, row.options)
    decoded = codec.decode(meta, arrays).restrict(covered)
    layers = int(meta.get("K", 0))
    return Method(row.name, codec.name, layers, codec.stored_bytes(arrays), decoded, sigmoid=row.sigmoid,
                  notes=row.notes, bytes_1024=codec.bytes_for_atlas(meta, arrays, 1024, 1024))


def build_methods(truth_meta, truth_arrays, samples: int, factor: int, log=print,
                  codecs=None, sample_bake=None) -> tuple[list[Method], dict, np.ndarray]:
    """Every report row of every codec (or of ``codecs``, names), built from every ``factor``-th truth
    lightmap. A codec whose bake keys the truth lacks is left out (with a line in the log)."""
    truth = truth_arrays["samples"]
    h, w = truth.shape[1:3]
    mask = truth_arrays["mask"]
    covered = np.flatnonzero(mask.reshape(-1))
    base = truth[::factor]  # the N-sample bake
    assert len(base) == samples
    base_meta = dict(truth_meta, N=samples)
    base_arrays = dict(truth_arrays, samples=base, phase=truth_arrays["phase"][::factor],
                       toward_sun=truth_arrays["toward_sun"][::factor])
    if sample_bake is not None:
        # what the truth knows at its own N x factor phases and an N-sample bake would not: the sun's
        # visibility transitions, searched from the N-sample grid (the truth's are exact at every truth
        # phase, which would flatter a codec that reads them)
        from viewer.signal.transitions import KEYS as SUNVIS_KEYS

        s_meta, s_arrays = sample_bake
        for key in SUNVIS_KEYS:
            base_arrays.pop(key, None)
            if key in s_arrays:
                base_arrays[key] = s_arrays[key]
        base_meta["sunvis"] = s_meta.get("sunvis")
    base_c = base.reshape(samples, h * w, 3)[:, covered]
    methods = []
    for name in (CODECS if codecs is None else codecs):
        codec = CODECS[name]
        try:
            codec.check_needs(base_arrays.keys(), "the truth bake")
        except UserError as exc:
            log(f"quality: leaving out the {name} codec: {exc}")
            continue
        for row in codec.report_rows(samples):
            methods.append(method_from_row(codec, row, base_meta, base_arrays, covered))
    return methods, {"covered": covered, "mask": mask, "h": h, "w": w, "samples_c": base_c}, base_c


def evaluate(method: Method, truth: np.ndarray, geometry: dict, samples: int, factor: int) -> dict:
    """The metrics of ``method`` against ``truth`` (P, H, W, 3) uint8; ``geometry``: the covered texels
    ``covered`` (T,) of ``mask`` (H, W), ``h``, ``w`` and, optionally, ``samples_c`` (N, T, 3) the
    baked samples at the covered texels (build_methods)."""
    covered, mask, h, w = geometry["covered"], geometry["mask"], geometry["h"], geometry["w"]
    samples_c = geometry.get("samples_c")
    if samples_c is None:
        samples_c = truth[::factor].reshape(samples, h * w, 3)[:, covered]
    total = len(truth)
    mse = np.empty(total)
    rings = np.zeros(total, dtype=np.int64)  # ringing texels per truth phase
    phases = np.arange(total) / total
    between = np.arange(total) % factor != 0
    wrap = np.arange(total) > (samples - 1) * factor  # strictly after the last sample
    for start in range(0, total, PHASE_CHUNK):
        j = np.arange(start, min(start + PHASE_CHUNK, total))
        got = method.at(phases[j])
        ref = truth[j].reshape(len(j), h * w, 3)[:, covered].astype(np.float32)
        ring_j = j[between[j] & ~wrap[j]]  # its samples around: (j // factor) and the next, both baked
        i0 = ring_j // factor
        before = samples_c[i0].astype(np.float32)
        after = samples_c[i0 + 1].astype(np.float32)
        if method.sigmoid:
            rows = {int(jj): r for r, jj in enumerate(ring_j)}
            for row in range(len(j)):
                t = hour(phases[j[row]])
                got[row] = sigmoid(got[row] / 255.0, t, SIGMOID_CURVE) * 255.0
                ref[row] = sigmoid(ref[row] / 255.0, t, SIGMOID_CURVE) * 255.0
                if int(j[row]) in rows:  # the curve is non-decreasing: the range maps onto the range
                    r = rows[int(j[row])]
                    before[r] = sigmoid(before[r] / 255.0, t, SIGMOID_CURVE) * 255.0
                    after[r] = sigmoid(after[r] / 255.0, t, SIGMOID_CURVE) * 255.0
        mse[j] = ((got - ref) ** 2).mean(axis=(1, 2))
        if len(ring_j):
            rings[ring_j] = ringing_texels(got[ring_j - start], before, after)
    ssim_j = (np.linspace(0, samples - 1, SSIM_PHASES).round().astype(int) * factor + factor // 2)
    ssim_values = []
    for j in ssim_j:
        got = method.at(phases[[j]])[0]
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
    worst_nowrap = int(np.argmax(np.where(wrap, -np.inf, mse)))
    ringing_phases = between & ~wrap
    return {
        "name": method.name,
        "family": method.family,
        "layers": method.layers,
        "bytes": int(method.bytes),
        "bytes_per_texel": (method.bytes / (h * w) if method.bytes_1024 is None
                            else method.bytes_1024 / (1024 * 1024)),  # at the default 1024 x 1024 atlas
        "psnr_db": _psnr(mse.mean()),
        "psnr_between_db": _psnr(mse[between].mean()),
        "psnr_at_samples_db": _psnr(mse[~between].mean()),
        "psnr_between_nowrap_db": _psnr(mse[between & ~wrap].mean()),
        "psnr_wrap_db": _psnr(mse[wrap].mean()),
        "ssim": float(np.mean(ssim_values)),
        "worst": {"phase": float(phases[worst]), "psnr_db": _psnr(mse[worst])},
        "worst_nowrap": {"phase": float(phases[worst_nowrap]), "psnr_db": _psnr(mse[worst_nowrap])},
        "ringing_share": float(rings[ringing_phases].sum() / max(1, ringing_phases.sum() * len(covered))),
        "ringing_codes": RINGING_CODES,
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
    sample_settings = BakeSettings(resolution=resolution, samples=samples)
    _, sample_meta, sample_arrays = load_or_bake(scene, sample_settings, progress=progress, log=log)
    methods, geometry, _ = build_methods(truth_meta, truth_arrays, samples, factor, log=log,
                                         sample_bake=(sample_meta, sample_arrays))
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


def _pct(share: float) -> str:
    return f"{100.0 * share:.2f}"


def format_table(results: list[dict]) -> str:
    head = (f"{'method':<28} {'layers':>6} {'MiB@1024':>9} {'PSNR':>7} {'between':>8} {'no-wrap':>8} {'wrap':>7} "
            f"{'SSIM':>7} {'worst (phase)':>15} {'worst no-wrap':>15} {'ring %':>7}")
    lines = [head, "-" * len(head)]
    for r in results:
        mib = r["bytes_per_texel"] * 1024 * 1024 / 2 ** 20
        lines.append(f"{r['name']:<28} {r['layers']:>6} {mib:>9.1f} {_db(r['psnr_db']):>7} {_db(r['psnr_between_db']):>8} "
                     f"{_db(r['psnr_between_nowrap_db']):>8} {_db(r['psnr_wrap_db']):>7} {r['ssim']:>7.4f} "
                     f"{_db(r['worst']['psnr_db']):>7} ({r['worst']['phase']:.3f}) "
                     f"{_db(r['worst_nowrap']['psnr_db']):>7} ({r['worst_nowrap']['phase']:.3f}) "
                     f"{_pct(r['ringing_share']):>7}")
    return "\n".join(lines)


def write_plot(results: list[dict], path: Path, resolution: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from viewer.assets import atomic_path

    colours = {"nearest": "tab:gray", "lerp": "tab:blue", "dct": "tab:red"}
    spare = iter(["tab:green", "tab:purple", "tab:orange", "tab:brown", "tab:pink", "tab:olive", "tab:cyan"])
    for family in dict.fromkeys(r["family"] for r in results):  # codecs added later get colours of their own
        if family not in colours:
            colours[family] = next(spare, "black")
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
        "over 32 phases halfway between samples. `worst, no wrap` is the PSNR of the worst truth phase with the "
        "wrap interval left out. `ringing` is the share of covered texels, over the phases between samples "
        f"(wrap interval left out), whose rebuilt value leaves the range of the two baked samples around it by "
        f"more than {RINGING_CODES} codes. `+sigmoid` rows compare method and truth both passed through "
        f"eq. 4.2 (its {SIGMOID_CURVE} curve); `+blur` rows use the 5x5 box prefilter against the unblurred truth. Memory is for the "
        "default 1024 x 1024 atlas.",
        "",
        "| method | layers | MiB @1024 | PSNR dB | between dB | between, no wrap dB | wrap dB | SSIM | worst dB (phase) "
        "| worst, no wrap dB (phase) | ringing % |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in report["methods"]:
        mib = r["bytes_per_texel"] * 1024 * 1024 / 2 ** 20
        lines.append(f"| {r['name']} | {r['layers']} | {mib:.1f} | {_db(r['psnr_db'])} | {_db(r['psnr_between_db'])} | "
                     f"{_db(r['psnr_between_nowrap_db'])} | {_db(r['psnr_wrap_db'])} | {r['ssim']:.4f} | {_db(r['worst']['psnr_db'])} "
                     f"({r['worst']['phase']:.3f}) | {_db(r['worst_nowrap']['psnr_db'])} ({r['worst_nowrap']['phase']:.3f}) | "
                     f"{_pct(r['ringing_share'])} |")
    if plot_path:
        rel = Path(plot_path).resolve()
        try:
            rel = rel.relative_to(Path(report_path).resolve().parent)
        except ValueError:
            pass
        lines += ["", f"![PSNR between samples against memory]({rel.as_posix()})"]
    return "\n".join(lines) + "\n"
