"""The one interface every render mode has, and the table of modes keyed by name.

A mode is prepared once with the renderer's shared resources, updated once per frame with the
frame's state (CPU work, uploads, off-screen passes) and rendered into the bound framebuffer.
The app, the screenshot command and the benchmark drive every mode through this interface.

Each mode also declares, as class attributes, where it appears: its number key (``hotkey``),
the names a user may give it (``implementations``), whether it draws other modes
(``composite``), whether ``dynlight bench`` times it (``benchmarked``) and whether it has a row
in the contact sheet (``contact_sheet``). The lists of viewer/render/modes/__init__.py are
derived from these, so a new mode is one file.
"""

from __future__ import annotations

import abc

from dataclasses import dataclass

from viewer import constants
from viewer.codec.sigmoid import CURVES, DEFAULT_CURVE

MODES: dict[str, type] = {}


def register(cls):
    if not cls.name or cls.name in MODES:
        raise ValueError(f"render mode name {cls.name!r} is empty or taken")
    taken = {m.hotkey: n for n, m in MODES.items() if m.hotkey is not None}
    if cls.hotkey is not None and (not 1 <= cls.hotkey <= 9 or cls.hotkey in taken):
        raise ValueError(f"render mode {cls.name!r}: hotkey {cls.hotkey} is outside 1..9 or taken "
                         f"({taken.get(cls.hotkey)})")
    MODES[cls.name] = cls
    return cls


SIGMOID_CURVES = CURVES + ("off",)  # FrameState.sigmoid: a curve of viewer/codec/sigmoid.py, or none


@dataclass
class FrameState:
    phase: float = 0.25  # in [0, 1)
    blur: bool = True  # gpu-idct / cpu-idct: the 5x5 box
    sigmoid: str = DEFAULT_CURVE  # gpu-idct / cpu-idct: the curve of eq. 4.2, one of SIGMOID_CURVES
    implementation: str = "fast"  # gpu-idct: "fast" or "thesis"
    light_only: bool = False  # show the light alone (albedo 1)
    exposure: float = constants.EXPOSURE
    compare: tuple = ("lerp", "gpu-idct")  # modes of the split / difference views

    def __post_init__(self):
        # True / False (the on/off switch this field used to be) mean the default curve / off
        if self.sigmoid is True or self.sigmoid is False:
            self.sigmoid = DEFAULT_CURVE if self.sigmoid else "off"
        if self.sigmoid not in SIGMOID_CURVES:
            raise ValueError(f"sigmoid must be one of {', '.join(SIGMOID_CURVES)}, got {self.sigmoid!r}")


class RenderMode(abc.ABC):
    name = ""
    hotkey: int | None = None  # the viewer's number key (1..9); MODE_ORDER is sorted by it
    implementations: tuple[str, ...] = ()  # variants a user names as "mode/impl"; the first is the default
    composite = False  # draws other modes (split, difference): never one side of a comparison
    benchmarked = True  # a row (one per implementation) of `dynlight bench`
    contact_sheet = True  # a row (one per implementation) of the contact sheet and the frame-time table

    def __init__(self, renderer):
        self.r = renderer
        self.ctx = renderer.ctx

    @classmethod
    def encodings(cls, data) -> tuple:
        """The encodings, (codec name, options) pairs, this mode asks ``data`` (a pipeline.ViewData)
        for: `view` has them made in the background after its first frame (ViewData.prepare)."""
        return ()

    def label(self, state: FrameState) -> str:
        return self.name

    def prepare(self) -> None:
        """Create GL resources (called once, lazily, before the first update)."""

    def update(self, state: FrameState) -> None:
        """Per-frame work before drawing: CPU rebuilds, uploads, off-screen passes."""

    @abc.abstractmethod
    def render(self, view_proj, state: FrameState) -> None:
        """Draw the scene into the bound framebuffer."""

    def held_bytes(self) -> int:
        """Bytes that ``leave`` would free now (as uploaded, or the CPU arrays' nbytes); 0 if none."""
        return 0

    def leave(self) -> None:
        """The renderer's frames stopped drawing this mode (the user switched to another): free what
        can be made again when it is next drawn (big textures, CPU copies), so that modes visited and
        left do not add up; the next ``update`` makes it again. The renderer releases the shared
        textures the mode took itself (Renderer.leave). Must be safe to call twice."""

    def release(self) -> None:
        """Free what ``prepare`` created."""


def texture_bytes(tex) -> int:
    """Bytes of a moderngl texture or texture array as uploaded (width x height x layers x components x
    the dtype's size)."""
    size = {"f1": 1, "u1": 1, "i1": 1, "nu1": 1, "ni1": 1, "f2": 2, "u2": 2, "i2": 2, "nu2": 2, "ni2": 2,
                "f4": 4, "u4": 4, "i4": 4}[tex.dtype]
    return int(tex.width * tex.height * getattr(tex, "layers", 1) * tex.components * size)
