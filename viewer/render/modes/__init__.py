"""Render modes, one module each, registered in MODES by name (see base.py)."""

from viewer.render.modes import compare, cpu_idct, gpu_idct, lerp, shadowmap  # noqa: F401 (registration)
from viewer.render.modes.base import MODES, FrameState, RenderMode

# The order of the number keys 1..7 and of reports.
MODE_ORDER = ("nearest", "lerp", "cpu-idct", "gpu-idct", "shadowmap", "split", "difference")
assert set(MODE_ORDER) == set(MODES), "every registered mode has a number key"

__all__ = ["MODES", "MODE_ORDER", "FrameState", "RenderMode"]
