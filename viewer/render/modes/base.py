"""The one interface every render mode has, and the table of modes keyed by name.

A mode is prepared once with the renderer's shared resources, updated once per frame with the
frame's state (CPU work, uploads, off-screen passes) and rendered into the bound framebuffer.
The app, the screenshot command and the benchmark drive every mode through this interface.
"""

from __future__ import annotations

import abc

from dataclasses import dataclass

from viewer import constants

MODES: dict[str, type] = {}


def register(cls):
    MODES[cls.name] = cls
    return cls


@dataclass
class FrameState:
    phase: float = 0.25  # in [0, 1)
    blur: bool = True  # gpu-idct / cpu-idct: the 5x5 box
    sigmoid: bool = True  # gpu-idct / cpu-idct: eq. 4.2
    implementation: str = "fast"  # gpu-idct: "fast" or "thesis"
    light_only: bool = False  # show the light alone (albedo 1)
    exposure: float = constants.EXPOSURE
    compare: tuple = ("lerp", "gpu-idct")  # modes of the split / difference views



class RenderMode(abc.ABC):
    name = ""

    def __init__(self, renderer):
        self.r = renderer
        self.ctx = renderer.ctx

    def label(self, state: FrameState) -> str:
        return self.name

    def prepare(self) -> None:
        """Create GL resources (called once, lazily, before the first update)."""

    def update(self, state: FrameState) -> None:
        """Per-frame work before drawing: CPU rebuilds, uploads, off-screen passes."""

    @abc.abstractmethod
    def render(self, view_proj, state: FrameState) -> None:
        """Draw the scene into the bound framebuffer."""

    def release(self) -> None:
        """Free what ``prepare`` created."""
