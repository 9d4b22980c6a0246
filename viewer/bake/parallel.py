"""Occlusion rays on every core: helper processes sharing the bake's ray origins.

embreex traces one ray at a time and holds Python's GIL while it does (measured here: two
threads reach 1.15 cores), so threads do not help. ``TracePool`` starts one helper process per
core (spawned, each with its own Embree scene of the same triangles) and puts the triangles,
the texels' ray origins, their tangent frames and the output slots in shared memory: a task is
only a few numbers (which texel rows, which direction), the rays never travel through a pipe.
Each task's rows are split into equal shares, one per helper; the bake's own process encodes
one sample while the helpers trace the next. Results are exactly those of a single process,
ray for ray.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import signal
from multiprocessing import shared_memory

import numpy as np

# Below this many rays per bake the pool's start (~1 s) costs more than it saves.
POOL_MIN_RAYS = 50_000_000


def cores() -> int:
    """Cores this process may use: its CPU affinity, capped by a cgroup CPU quota (containers
    started with --cpus see every core of the host but get a share of them)."""
    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    try:
        quota, period = open("/sys/fs/cgroup/cpu.max").read().split()[:2]
        if quota != "max":
            n = min(n, max(1, int(int(quota) / int(period))))
    except (OSError, ValueError):
        pass
    return n


def shared_memory_free() -> int | None:
    """Bytes free in /dev/shm, where shared memory lives (64 MiB in a default Docker container),
    or None where it cannot be told."""
    import shutil

    try:
        return shutil.disk_usage("/dev/shm").free
    except OSError:
        return None


class _Shared:
    """A numpy array in shared memory (created here, or attached by name in a worker)."""

    def __init__(self, shape, dtype, name=None, data=None):
        dtype = np.dtype(dtype)
        size = max(int(np.prod(shape)) * dtype.itemsize, 1)
        self.shm = shared_memory.SharedMemory(name=name, create=name is None, size=size)
        self.array = np.ndarray(shape, dtype=dtype, buffer=self.shm.buf)
        if data is not None:
            self.array[...] = data
        self.spec = (self.shm.name, tuple(shape), dtype.str)

    def close(self, unlink=False):
        del self.array
        self.shm.close()
        if unlink:
            self.shm.unlink()


def _sun_rows(tracer, origins, rows, direction, out):
    """out[a:b] = fraction of each texel's jittered points that see ``direction``, for (a, b) in rows."""
    from viewer.bake.raytrace import sun_visibility

    for a, b in rows:
        out[a:b] = sun_visibility(tracer, origins[a:b], direction)


def _sky_rows(tracer, origins, frame, a, b, local, first, out):
    """out[a:b] = how many of the sky rays ``local`` (directions in the texels' frames; ray k of the
    set leaves from jittered point (first + k) mod M) see the sky, for texels a..b."""
    from viewer.bake.raytrace import sky_free_count

    out[a:b] = sky_free_count(tracer, origins[a:b], frame[3 * a:3 * b], local, first)


def _gather_rows(tracer, origins, frame, a, b, local, first, out, gather):
    """_sky_rows with closest-hit rays that also record the bounce light's gather (raytrace.gather_free_count)."""
    from viewer.bake.raytrace import gather_free_count

    out[a:b] = gather_free_count(tracer, origins[a:b], frame[3 * a:3 * b], local, first, gather, a)


@contextlib.contextmanager
def _sigint_ignored():
    """SIGINT ignored while helpers start: Ctrl-C reaches the whole process group, and the bake's
    own process handles it (and stops the helpers). A process started with SIGINT ignored keeps it
    ignored (Python installs its KeyboardInterrupt handler only over the default disposition), so
    no helper prints a traceback of its own, even one interrupted while it is still starting."""
    try:
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread: nothing to change
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _worker(conn, specs):
    from viewer.bake.raytrace import OcclusionTracer
    from viewer.threads import single_threaded_blas

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # as it started (_sigint_ignored), whatever happens
    single_threaded_blas().__enter__()  # this process only traces: no spinning BLAS threads
    shared = {key: _Shared(shape, dtype, name=name) for key, (name, shape, dtype) in specs.items()}
    tracer = OcclusionTracer(shared["triangles"].array.reshape(-1, 3, 3))
    origins, out = shared["origins"].array, shared["out"].array
    conn.send("ready")
    try:
        while True:
            task = conn.recv()
            if task is None:
                break
            tracer.rays, tracer.embree_s = 0, 0.0
            if task[0] == "sun":
                _, rows, direction, slot = task
                _sun_rows(tracer, origins, rows, direction, out[slot])
            elif task[0] == "gather":
                _, a, b, local, first, slot = task
                gather = {key[7:]: s.array for key, s in shared.items() if key.startswith("gather_")}
                gather["resolution"] = int(round(len(gather["row_of_texel"]) ** 0.5))
                gather.setdefault("face_emit", None)
                _gather_rows(tracer, origins, shared["frame"].array, a, b, local, first, out[slot], gather)
            else:
                _, a, b, local, first, slot = task
                _sky_rows(tracer, origins, shared["frame"].array, a, b, local, first, out[slot])
            conn.send((tracer.rays, tracer.embree_s))
    finally:
        for s in shared.values():
            s.close()
        conn.close()


def _split(rows, parts: int):
    """Row ranges [(a, b), ...] cut into ``parts`` lists of about equal row counts, in order."""
    total = sum(b - a for a, b in rows)
    cuts = [total * (i + 1) // parts for i in range(parts)]
    out = [[] for _ in range(parts)]
    share = done = 0
    for a, b in rows:
        while a < b:
            while cuts[share] <= done:
                share += 1
            take = min(b - a, cuts[share] - done)
            out[share].append((a, a + take))
            a += take
            done += take
    return out


class TracePool:
    """Sun and sky visibility of the bake's texels, on ``workers`` helper processes or in this one.

    With helpers, this process only hands out work and uses the results: ``submit_sun`` sends a
    sample's rays and returns at once, so the bake can encode the previous sample while the
    helpers trace the next one (``collect`` waits for a sample's result). Two output slots in
    shared memory hold the sample being traced and the one being used.

    origins (T, M, 3) float32: each texel's M jittered, offset ray origins; frame (3T, 3) float32
    (optional, for the sky): per texel the rows of its tangent frame (raytrace.sky_visibility).
    ``rays`` counts every ray; ``embree_s`` is the time each tracing process spent inside Embree,
    averaged over them: rays / embree_s is Embree's own throughput on these cores, with nothing of
    the pool's overhead or of uneven shares in it. Where /dev/shm cannot hold the shared arrays the
    pool runs in this process alone (``workers`` becomes 0, ``note`` says why).
    """

    SLOTS = 2

    def __init__(self, triangles: np.ndarray, origins: np.ndarray, frame: np.ndarray | None = None,
                 workers: int | None = None, gather: dict | None = None):
        from viewer.bake.raytrace import OcclusionTracer

        self.workers = cores() if workers is None else workers
        self.tracer = None  # this process's own Embree scene, built only when it traces alone
        self.origins = origins
        self.rays, self.embree_s = 0, 0.0
        self.note = None
        self._shared, self._conns, self._procs = {}, [], []
        self.out = np.zeros((self.SLOTS, len(origins)), dtype=np.float32)
        self._pending: dict[int, bool] = {}
        # the bounce light's gather (sky rays traced as closest-hit rays, raytrace.gather_free_count):
        # inputs face_uv, row_of_texel, face_emit (or None), rays; outputs hits, back, emit
        self.gather = None
        self.gathering = False
        if gather is not None:
            t = len(origins)
            self.gather = {"face_uv": np.ascontiguousarray(gather["face_uv"], dtype=np.float32),
                           "row_of_texel": np.ascontiguousarray(gather["row_of_texel"], dtype=np.int32),
                           "hits": np.full((int(gather["rays"]), t), -1, dtype=np.int32),
                           "back": np.zeros(t, dtype=np.int32)}
            if gather.get("face_twin") is not None:
                self.gather["face_twin"] = np.ascontiguousarray(gather["face_twin"], dtype=np.int32)
            if gather.get("face_emit") is not None:
                self.gather["face_emit"] = np.ascontiguousarray(gather["face_emit"], dtype=np.float32)
                self.gather["emit"] = np.zeros((t, 3), dtype=np.float32)
            self.gathering = True
        need = origins.nbytes + np.asarray(triangles, dtype=np.float32).nbytes + self.out.nbytes \
            + (0 if frame is None else frame.nbytes) \
            + (0 if self.gather is None else sum(a.nbytes for a in self.gather.values()))
        free = shared_memory_free()
        if self.workers > 0 and free is not None and need > 0.8 * free:
            self.note = (f"/dev/shm has {free / 2**20:.0f} MiB free, the helper processes would share "
                         f"{need / 2**20:.0f} MiB: tracing on one core")
            self.workers = 0
        if self.workers <= 0:
            self.workers = 0
            self.tracer = OcclusionTracer(triangles)
            return
        try:
            self._shared = {
                "triangles": _Shared((len(triangles) * 3, 3), np.float32, data=np.asarray(triangles).reshape(-1, 3)),
                "origins": _Shared(origins.shape, np.float32, data=origins),
                "out": _Shared(self.out.shape, np.float32),
            }
            if frame is not None:
                self._shared["frame"] = _Shared(frame.shape, np.float32, data=frame)
            if self.gather is not None:
                for key, value in self.gather.items():
                    self._shared["gather_" + key] = _Shared(value.shape, value.dtype, data=value)
                    self.gather[key] = self._shared["gather_" + key].array
            self.origins = self._shared["origins"].array
            self.out = self._shared["out"].array
            specs = {k: s.spec for k, s in self._shared.items()}
            ctx = mp.get_context("spawn")
            with _sigint_ignored():  # inherited by the helpers from their first instruction on
                for _ in range(self.workers):
                    parent, child = ctx.Pipe()
                    proc = ctx.Process(target=_worker, args=(child, specs), daemon=True)
                    proc.start()
                    child.close()
                    self._conns.append(parent)
                    self._procs.append(proc)
            for conn in self._conns:  # started and holding their Embree scenes: not timed as tracing
                if conn.recv() != "ready":
                    raise RuntimeError("a tracing process did not start")
        except BaseException:
            self.close()
            raise

    def _count(self, rays: int, embree_s: float, processes: int) -> None:
        self.rays += rays
        self.embree_s += embree_s / processes

    def _gather(self) -> None:
        """Wait for one reply from every helper (the oldest task each has) and count it."""
        rays = embree_s = 0.0
        for conn in self._conns:
            worker_rays, worker_s = conn.recv()
            rays += worker_rays
            embree_s += worker_s
        self._count(int(rays), embree_s, len(self._conns))

    def submit_sun(self, rows, direction: np.ndarray, slot: int) -> None:
        """Start tracing the sun visibility of the texels in the row ranges ``rows`` into ``slot``."""
        if slot in self._pending:
            raise RuntimeError(f"slot {slot} still holds a result nobody collected")
        direction = np.asarray(direction, dtype=np.float32)
        self.out[slot] = 0.0
        rows = list(rows)
        if not self._conns:
            self.tracer.rays, self.tracer.embree_s = 0, 0.0
            _sun_rows(self.tracer, self.origins, rows, direction, self.out[slot])
            self._count(self.tracer.rays, self.tracer.embree_s, 1)
        else:
            for conn, share in zip(self._conns, _split(rows, len(self._conns))):
                conn.send(("sun", share, direction, slot))
        self._pending[slot] = True

    def collect(self, slot: int) -> np.ndarray:
        """(T,) float32: the result of the oldest submitted sample, which is in ``slot``, 0 outside its rows."""
        if not self._pending.pop(slot, False):
            raise RuntimeError(f"nothing was submitted to slot {slot}")
        if self._conns:
            self._gather()
        return self.out[slot].copy()

    def sun_visibility(self, rows, direction: np.ndarray) -> np.ndarray:
        """(T,) float32: the sun visibility of the texels in the row ranges ``rows``, 0 elsewhere."""
        self.submit_sun(rows, direction, 0)
        return self.collect(0)

    def sky_free_count(self, frame: np.ndarray, local: np.ndarray, first: int = 0) -> np.ndarray:
        """(T,) float32: how many of the rays ``local`` (rays, 3) see the sky from each texel
        (raytrace.sky_free_count, split over the processes by texel rows)."""
        t = len(self.origins)
        kind = "gather" if self.gathering else "sky"
        if not self._conns:
            self.tracer.rays, self.tracer.embree_s = 0, 0.0
            if kind == "gather":
                gather = dict(self.gather, resolution=int(round(len(self.gather["row_of_texel"]) ** 0.5)))
                gather.setdefault("face_emit", None)
                _gather_rows(self.tracer, self.origins, frame, 0, t, local, first, self.out[0], gather)
            else:
                _sky_rows(self.tracer, self.origins, frame, 0, t, local, first, self.out[0])
            self._count(self.tracer.rays, self.tracer.embree_s, 1)
            return self.out[0].copy()
        bounds = np.linspace(0, t, len(self._conns) + 1).astype(int)
        for conn, a, b in zip(self._conns, bounds[:-1], bounds[1:]):
            conn.send((kind, int(a), int(b), local, first, 0))
        self._gather()
        return self.out[0].copy()

    def gather_result(self, copy: bool = True) -> dict:
        """The gather's outputs (hits (M, T), back (T,), emit (T, 3) where there is emission): copies,
        or with ``copy=False`` the pool's own arrays (in shared memory: valid until the pool closes)."""
        return {k: np.array(self.gather[k]) if copy else self.gather[k]
                for k in ("hits", "back", "emit") if k in self.gather}

    def close(self) -> None:
        for conn in self._conns:
            try:
                conn.send(None)
            except OSError:
                pass
        for proc in self._procs:
            proc.join(timeout=5)
            if proc.is_alive():
                proc.terminate()
        for conn in self._conns:
            conn.close()
        self._conns, self._procs = [], []
        self.origins = self.out = None
        for s in self._shared.values():
            s.close(unlink=True)
        self._shared = {}

    def __enter__(self):
        from viewer.threads import single_threaded_blas

        self._blas = single_threaded_blas()  # spinning BLAS threads would steal the workers' cores
        self._blas.__enter__()
        return self

    def __exit__(self, *exc):
        self._blas.__exit__(*exc)
        self.close()
        return False
