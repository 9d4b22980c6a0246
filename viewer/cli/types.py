"""The command line's argument types, in one place.

Each turns an argument's text into its value, or raises ``argparse.ArgumentTypeError`` saying
what was expected; argparse names the option (``dynlight: error: argument --phase: ...``) and
the command exits with status 2 before any work is done. String defaults go through the type
too (argparse converts them), so a command always sees the value.
"""

from __future__ import annotations

import argparse
import math

MAX_PHASES = 16  # frames in a `shot --phases` strip
MAX_SIDE = 16384  # pixels: the largest --size side (GL_MAX_TEXTURE_SIZE of common drivers)


def integer(text: str) -> int:
    try:
        return int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None


def positive_int(text: str) -> int:
    value = integer(text)
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return value


def number(text: str) -> float:
    """Any float ('nan' and 'inf' included: the settings that take one check its range)."""
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None


def phase(text: str) -> float:
    """A phase of the sun's cycle: a finite number in [0, 1)."""
    value = number(text)
    if not (math.isfinite(value) and 0.0 <= value < 1.0):
        raise argparse.ArgumentTypeError(f"must be in [0, 1), got {text}")
    return value


def phases(text: str) -> tuple[float, ...]:
    """1 to MAX_PHASES comma-separated phases, each in [0, 1)."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a comma-separated list of phases, got {text!r}") from None
    if not all(math.isfinite(p) and 0.0 <= p < 1.0 for p in values) or not 1 <= len(values) <= MAX_PHASES:
        raise argparse.ArgumentTypeError(f"must list 1 to {MAX_PHASES} phases in [0, 1), got {text}")
    return values


def size(text: str) -> tuple[int, int]:
    """'WxH' -> (W, H) pixels, each side in [1, MAX_SIDE]."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH such as 1920x1080, got {text!r}") from None
    if not (1 <= w <= MAX_SIDE and 1 <= h <= MAX_SIDE):
        raise argparse.ArgumentTypeError(f"must be between 1x1 and {MAX_SIDE}x{MAX_SIDE}, got {text}")
    return w, h


def mode(text: str) -> str:
    """A render mode of the registry, with its implementation where it has several ('gpu-idct/thesis')."""
    from viewer.errors import UserError
    from viewer.headless import parse_mode

    try:
        parse_mode(text)
    except UserError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def camera(text: str) -> tuple[float, ...]:
    """An orbit camera: yaw,pitch,distance (degrees, degrees, metres), optionally followed by the
    orbit's centre x,y,z (metres); a pitch in [-90, 90], a distance > 0."""
    try:
        values = tuple(float(v) for v in text.split(","))
        if len(values) not in (3, 6):
            raise ValueError
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected yaw,pitch,distance or yaw,pitch,distance,x,y,z, got {text!r}") \
            from None
    _, pitch, distance = values[:3]
    if not (all(math.isfinite(v) for v in values) and distance > 0 and -90 <= pitch <= 90):
        raise argparse.ArgumentTypeError(f"needs finite values, a pitch in [-90, 90] and a distance > 0, got {text}")
    return values


def view_quantizers() -> tuple[str, ...]:
    """The quantizers of the viewer's DCT layers: those its codec takes, its default first."""
    from viewer.codec.registry import accepted_quantizers, get_codec

    return accepted_quantizers(get_codec("dct"))


def view_quantizer(text: str) -> str:
    """A quantizer the viewer's DCT layers take (viewer/codec/quantize.py, through the codec)."""
    from viewer.codec.quantize import QUANTIZERS

    choices = view_quantizers()
    if text not in choices:
        what = "unknown quantizer" if text not in QUANTIZERS else "the viewer's dct layers take no quantizer"
        raise argparse.ArgumentTypeError(f"{what} {text!r}: use one of {', '.join(choices)}")
    return text

