"""Keeping BLAS to one thread where other work needs the cores, and splitting a band of rows over
the cores where the rasterizer waits anyway (BandPool).

OpenBLAS's threads spin for a while after each call and steal the cores that the next piece of
work needs: a software rasterizer about to draw (measured: the next scene pass of cpu-idct took
49 instead of 35 ms at 1920x1080 on llvmpipe, 2 cores), or the bake's ray-tracing processes
(measured: with BLAS threads spinning, a second tracing process added nothing to the sky term).
"""

from __future__ import annotations

import os

_CONTROLLER = None


def single_threaded_blas():
    """A context limiting BLAS to one thread."""
    global _CONTROLLER
    from threadpoolctl import ThreadpoolController

    if _CONTROLLER is None:
        _CONTROLLER = ThreadpoolController()
    return _CONTROLLER.limit(limits=1, user_api="blas")


def cores() -> int:
    """Cores this process may use: its CPU affinity, capped by a cgroup CPU quota (containers
    started with --cpus see every core of the host but get a share of them)."""
    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    try:
        with open("/sys/fs/cgroup/cpu.max") as fh:
            quota, period = fh.read().split()[:2]
        if quota != "max":
            n = min(n, max(1, int(int(quota) / int(period))))
    except (OSError, ValueError):
        pass
    return n


class BandPool:
    """Runs fn(a, b, i) on ``parts`` shares [a, b) of a band of rows at once, share 0 on the calling
    thread and the others on helper threads (fn releases the GIL: a compiled loop, or a BLAS product
    under single_threaded_blas). The keyframe rebuilds of `cpu-idct` and `sunvis` use it on a
    software rasterizer, whose own threads wait for the scene meanwhile. ``parts`` defaults to the
    cores (``cores()``), at most ``most``."""

    def __init__(self, most: int = 4):
        from concurrent.futures import ThreadPoolExecutor

        self.parts = max(1, min(cores(), most))
        self._pool = ThreadPoolExecutor(self.parts - 1) if self.parts > 1 else None

    def map(self, fn, row0: int, row1: int, min_rows: int = 1) -> list:
        """[fn(a, b, i) for the shares i of rows [row0, row1)], in order; one share below
        ``min_rows`` rows a share."""
        parts = max(1, min(self.parts, (row1 - row0) // max(1, min_rows)))
        bounds = [row0 + (row1 - row0) * i // parts for i in range(parts + 1)]
        jobs = [self._pool.submit(fn, bounds[i], bounds[i + 1], i) for i in range(1, parts)]
        first = fn(bounds[0], bounds[1], 0)
        return [first] + [job.result() for job in jobs]

    def shutdown(self) -> None:
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None
