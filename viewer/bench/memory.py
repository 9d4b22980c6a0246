"""The benchmark's memory table: bytes each mode keeps on the GPU (as uploaded), the process's
resident memory after each mode's first use (measured), and the bytes on disk. The memory probe,
mode by mode, is probe.py."""

from __future__ import annotations

import os

import numpy as np
from pathlib import Path

from viewer import constants
from viewer.codec.quantize import QUANTIZERS
from viewer.render.keyframes import KEYFRAME_FORMAT, SLOTS

RESIDENT_BEFORE = "before any mode"  # the key of the resident size before the first mode ran


def resident_bytes() -> dict:
    """{"rss": resident bytes now, "peak": the highest so far} of this process (viewer.budget);
    a key is missing where the platform does not tell."""
    from viewer.budget import peak_resident_bytes
    from viewer.budget import process_resident_bytes as now

    return {k: v for k, v in (("rss", now()), ("peak", peak_resident_bytes())) if v is not None}


def _coeff_bytes(data) -> int:
    stored = data.coeffs["none"]  # shapes only: the layers may be on the GPU alone by now
    shape = stored.shape("coeffs") if hasattr(stored, "shape") else stored["coeffs"].shape
    return int(np.prod(shape)) * np.dtype(QUANTIZERS[data.quantizer].dtype).itemsize


def gpu_table(data, renderer) -> dict:
    """{mode: {part: bytes, ..., "mesh": bytes, "total": bytes}}: what each mode keeps on the GPU while it
    is drawn, as uploaded (a mode that is left frees its big parts: Renderer.leave)."""
    w, h = data.lightmap_size
    n = data.samples
    texel = w * h
    coeff_bytes = _coeff_bytes(data)
    slot_count = SLOTS
    gpu = {
        "nearest": {"samples": n * texel * 3},
        "lerp": {"samples": n * texel * 3},
        "cpu-idct": {f"keyframes ({slot_count} x {KEYFRAME_FORMAT})": slot_count * texel * 4},
        "gpu-idct/fast": {"coefficients (blur5)": coeff_bytes,
                          f"keyframes ({slot_count} x {KEYFRAME_FORMAT})": slot_count * texel * 4},
        "gpu-idct/thesis": {"coefficients": coeff_bytes},
        "shadowmap": {"depth map": constants.SHADOW_TEX_SZ ** 2 * 4, "sky visibility (R32F)": texel * 4},
    }
    for name, mode in getattr(renderer, "_modes", {}).items():  # modes that say what they hold
        if name not in gpu and hasattr(mode, "gpu_bytes"):
            gpu[name] = dict(mode.gpu_bytes())
    for mode in gpu:
        gpu[mode]["mesh"] = renderer.mesh.buffer.size
        gpu[mode]["total"] = sum(v for key, v in gpu[mode].items() if key != "total")
    return gpu


def mode_gpu_bytes(data, renderer, mode: str) -> int | None:
    """The GPU bytes of ``mode`` ('name' or 'name/impl') while drawn (gpu_table), None where it does not
    say."""
    table = gpu_table(data, renderer)
    entry = table.get(mode) or table.get(mode.partition("/")[0])
    return None if entry is None else entry["total"]


def memory_report(data, renderer, resident: dict, bake_path=None) -> dict:
    """``resident``: {RESIDENT_BEFORE or mode: resident_bytes()} in the order the modes first ran."""
    w, h = data.lightmap_size
    n, k = data.samples, data.keep
    texel = w * h
    coeff_bytes = _coeff_bytes(data)
    gpu = gpu_table(data, renderer)
    # cpu-idct keeps the float32 layers of the prefilter in use, K x H x W x 3 (render/modes/cpu_idct.py)
    cpu = {"cpu-idct": {"dequantized coefficients (float32, RAM)": k * texel * 3 * 4}}
    disk = {"raw samples (N x H x W x 3 uint8)": n * texel * 3,
            f"coefficients K={k} ({data.quantizer})": coeff_bytes}
    if bake_path and Path(bake_path).exists():
        from viewer.codec.registry import get_codec
        from viewer.pipeline import encoding_path

        codec = get_codec(data.coeff_meta.get("codec", "dct"))
        disk["bake file (npz, deflate)"] = os.path.getsize(bake_path)
        for pre in ("none", "blur5"):
            p = encoding_path(Path(bake_path), codec, {"K": k, "quantizer": data.quantizer, "prefilter": pre})
            if p.exists():
                disk[f"encoded file, prefilter {pre} (npz, deflate)"] = os.path.getsize(p)
    return {"gpu_bytes": gpu, "cpu_bytes": cpu, "disk_bytes": disk,
            "resident_bytes": {k: v.get("rss") for k, v in resident.items()},
            "resident_peak_bytes": resident_bytes().get("peak"),
            "resident_note": ("resident memory (VmRSS) of the whole process right after the mode's first "
                              "full-screen run, the modes run in this order, each leaving the one before (its "
                              "big textures and CPU copies freed, Renderer.leave), so each includes what the "
                              "modes before it still hold once left; on a software rasterizer textures live "
                              "in this memory too"),
            "note": "GPU bytes as uploaded (RGB); drivers may pad RGB textures to RGBA"}
