"""The contrast curve of the thesis's eq. 4.2, defined once (the GLSL copy is tested against it).

On a value x in [0, 1] at hour t (``viewer.light.hour``: 6 + 12 p):

    f(x, t) = x + a(t) x (x - 1/2)(x - 1)
    k(t)    = (1 + lambda) / 4 - lambda |t / 12 - 1|
    a(t)    = (1 - 4k) / (k (1 - k)(1 - 2k))

This is the thesis's ``a x^3 + b x^2 + c x`` with b = -3a/2 and c = a/2 + 1 (the printed
b = 3a/2 lost its minus sign, ERRATA 2): f(0) = 0, f(1/2) = 1/2, f(1) = 1, and f(k) = 1/2 - k.
a < 0 raises contrast (noon), a > 0 lowers it (morning and evening).

A property the thesis does not mention: the cubic is monotonic on [0, 1] only for
-2 <= a <= 4. Its slope is f'(x) = 1 + a g(x) with g(x) = 3x^2 - 3x + 1/2, and g ranges over
[-1/4, 1/2] on [0, 1] (-1/4 at x = 1/2, 1/2 at x = 0 and 1); f' is linear in a, so f' >= 0 on
all of [0, 1] iff both 1 + a/2 >= 0 (a >= -2) and 1 - a/4 >= 0 (a <= 4). With lambda = 0.35,
a(12) = -4.8, so between about 10:29 and 13:31 the cubic dips below 0 near black and above 1
near white. The output is clipped to [0, 1], which keeps f non-decreasing but crushes a range to
black (at noon every x < 0.23, i.e. codes below ~59) and to white.

Two named curves (``CURVES``; the viewer's ``--sigmoid monotone|thesis|off``):

* ``monotone`` (the default): a(t) clamped to [-2, 4]. The same curve wherever the thesis's
  cubic is monotonic, and the steepest monotonic one elsewhere: f is non-decreasing with
  f(0) = 0 and f(1) = 1, so it stays in [0, 1] (the clip does nothing) and crushes nothing.
* ``thesis``: the thesis's exact a(t), clipped.
"""

from __future__ import annotations

import numpy as np

LAMBDA = 0.35  # the thesis's value
A_MONOTONE_RANGE = (-2.0, 4.0)  # a(t) for which f is monotonic on [0, 1]
CURVES = ("monotone", "thesis")  # the named curves ("off", no curve, is the viewer's third choice)
DEFAULT_CURVE = "monotone"


def check_curve(curve: str) -> str:
    if curve not in CURVES:
        raise ValueError(f"unknown sigmoid curve {curve!r}: use one of {', '.join(CURVES)}")
    return curve


def contrast_k(hour, lam: float = LAMBDA):
    return (1.0 + lam) / 4.0 - lam * np.abs(np.asarray(hour, dtype=np.float64) / 12.0 - 1.0)


def contrast_a(hour, curve: str = DEFAULT_CURVE, lam: float = LAMBDA):
    """a(t) of the curve named ``curve`` ('monotone': clamped to A_MONOTONE_RANGE; 'thesis': exact)."""
    k = contrast_k(hour, lam)
    a = (1.0 - 4.0 * k) / (k * (1.0 - k) * (1.0 - 2.0 * k))
    return np.clip(a, *A_MONOTONE_RANGE) if check_curve(curve) == "monotone" else a


def sigmoid(x, hour, curve: str = DEFAULT_CURVE, lam: float = LAMBDA):
    """f(x, t), clipped to [0, 1]. x array in [0, 1], hour scalar (or broadcastable)."""
    x = np.asarray(x, dtype=np.float64)
    a = contrast_a(hour, curve, lam)
    return np.clip(x + a * x * (x - 0.5) * (x - 1.0), 0.0, 1.0)
