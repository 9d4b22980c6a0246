"""Keeping BLAS to one thread where other work needs the cores.

OpenBLAS's threads spin for a while after each call and steal the cores that the next piece of
work needs: a software rasterizer about to draw (measured: the next scene pass of cpu-idct took
49 instead of 35 ms at 1920x1080 on llvmpipe, 2 cores), or the bake's ray-tracing processes
(measured: with BLAS threads spinning, a second tracing process added nothing to the sky term).
"""

from __future__ import annotations

_CONTROLLER = None


def single_threaded_blas():
    """A context limiting BLAS to one thread."""
    global _CONTROLLER
    from threadpoolctl import ThreadpoolController

    if _CONTROLLER is None:
        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER.limit(limits=1, user_api="blas")
