"""The benchmark's memory table: bytes each mode keeps on the GPU (as uploaded), the process's
resident memory after each mode's first use (measured), and the bytes on disk."""

from __future__ import annotations

import os
from pathlib import Path

from viewer import constants
from viewer.render.keyframes import KEYFRAME_FORMAT, SLOTS

RESIDENT_BEFORE = "before any mode"  # the key of the resident size before the first mode ran


def resident_bytes(status: str = "/proc/self/status") -> dict:
    """{"rss": VmRSS, "peak": VmHWM} of this process in bytes (Linux); empty where /proc has none."""
    out = {}
    try:
        with open(status) as fh:
            for line in fh:
                key, _, value = line.partition(":")
                if key in ("VmRSS", "VmHWM"):
                    number, unit = value.split()
                    assert unit == "kB", line
                    out["rss" if key == "VmRSS" else "peak"] = int(number) * 1024
    except OSError:
        pass
    return out


def memory_report(data, renderer, resident: dict, bake_path=None) -> dict:
    """``resident``: {RESIDENT_BEFORE or mode: resident_bytes()} in the order the modes first ran."""
    w, h = data.lightmap_size
    n, k = data.samples, data.keep
    texel = w * h
    coeff_bytes = int(data.coeffs["none"]["coeffs"].nbytes)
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
    for mode in gpu:
        gpu[mode]["mesh"] = renderer.mesh.buffer.size
        gpu[mode]["total"] = sum(v for key, v in gpu[mode].items() if key != "total")
    cpu = {"cpu-idct": {"dequantized coefficients (float32, RAM)": int(data.decoded("blur5").nbytes)}}
    disk = {"raw samples (N x H x W x 3 uint8)": n * texel * 3,
            f"coefficients K={k} ({data.quantizer})": coeff_bytes}
    if bake_path and Path(bake_path).exists():
        disk["bake file (npz, deflate)"] = os.path.getsize(bake_path)
        for pre in ("none", "blur5"):
            p = Path(bake_path).with_name(f"{Path(bake_path).stem}-k{k}-{data.quantizer}-{pre}.npz")
            if p.exists():
                disk[f"encoded file, prefilter {pre} (npz, deflate)"] = os.path.getsize(p)
    return {"gpu_bytes": gpu, "cpu_bytes": cpu, "disk_bytes": disk,
            "resident_bytes": {k: v.get("rss") for k, v in resident.items()},
            "resident_peak_bytes": resident_bytes().get("peak"),
            "resident_note": ("resident memory (VmRSS) of the whole process right after the mode's first "
                              "full-screen run, the modes run in this order, so each includes what the modes "
                              "before it still hold; on a software rasterizer textures live in this memory too"),
            "note": "GPU bytes as uploaded (RGB); drivers may pad RGB textures to RGBA"}


