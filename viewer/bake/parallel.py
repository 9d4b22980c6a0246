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
import signal
from multiprocessing import shared_memory

import numpy as np

from viewer.threads import cores

# Below this many rays per bake the pool's start (~1 s) costs more than it saves.
POOL_MIN_RAYS = 50_000_000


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


def _sun_rows(tracer, origins, rows, direction, out, bits=None):
    """out[a:b] = fraction of each texel's jittered points that see ``direction``, for (a, b) in rows;
    ``bits`` (T, B) uint8 (optional): each point's visibility bit too (viewer/bake/transitions.py)."""
    from viewer.bake.raytrace import sun_visibility

    if bits is not None:
        from viewer.bake.transitions import sun_visibility_bits

        for a, b in rows:
            out[a:b] = sun_visibility_bits(tracer, origins[a:b], direction, bits[a:b])
        return
    for a, b in rows:
        out[a:b] = sun_visibility(tracer, origins[a:b], direction)


def _bisect_rows(tracer, origins, specs, a, b, yaw_deg):
    """The transition search's bisection of point switches a..b (transitions.bisect_switches):
    ``specs`` names the shared arrays point, before, lo, hi, steps (in) and switch (out)."""
    from viewer.bake.transitions import bisect_switches

    arrays = {key: _Shared(shape, dtype, name=name) for key, (name, shape, dtype) in specs.items()}
    x = None
    try:
        x = {key: s.array[a:b] for key, s in arrays.items()}
        x["switch"][...] = bisect_switches(tracer, origins.reshape(-1, 3), x["point"], x["before"], x["lo"], x["hi"],
                                           x["steps"], yaw_deg)
    finally:
        x = None  # the views go before their shared memory closes
        for s in arrays.values():
            s.close()


def _sky_rows(tracer, origins, frame, a, b, local, first, out):
    """out[a:b] = how many of the sky rays ``local`` (directions in the texels' frames; ray k of the
    set leaves from jittered point (first + k) mod M) see the sky, for texels a..b."""
    from viewer.bake.raytrace import sky_free_count

    out[a:b] = sky_free_count(tracer, origins[a:b], frame[3 * a:3 * b], local, first)


def _gather_rows(tracer, origins, frame, a, b, local, first, out, gather):
    """_sky_rows with closest-hit rays that also record the bounce light's gather (raytrace.gather_free_count)."""
    from viewer.bake.raytrace import gather_free_count

    out[a:b] = gather_free_count(tracer, origins[a:b], frame[3 * a:3 * b], local, first, gather, a)


def _segment_rows(tracer, block, a, b, out):
    """out[a:b] = 1 where the segment of row r of ``block`` (n, 7) float32 (origin, unit direction,
    length) is occluded, for rows a..b."""
    rows = block[a:b]
    out[a:b] = tracer.segments_occluded(np.ascontiguousarray(rows[:, 0:3]), np.ascontiguousarray(rows[:, 3:6]),
                                        np.ascontiguousarray(rows[:, 6]))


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


def _warm_gather() -> float:
    """Seconds to import and compile (or load from numba's cache) the gather's compiled loops
    (viewer/bake/kernels.py), done as a process of the pool starts, as its Embree scene is built."""
    import time

    from viewer.bake.kernels import warm

    start = time.perf_counter()
    warm()
    return time.perf_counter() - start


def _task_sun(tracer, shared, rows, direction, slot):
    bits = shared["sunbits"].array[slot] if "sunbits" in shared else None
    _sun_rows(tracer, shared["origins"].array, rows, direction, shared["out"].array[slot], bits)


def _task_bisect(tracer, shared, specs_k, a, b, yaw_deg):
    _bisect_rows(tracer, shared["origins"].array, specs_k, a, b, yaw_deg)


def _task_segments(tracer, shared, block_spec, out_spec, a, b):
    # arrays of this task only, in shared memory of their own
    block, seg_out = _Shared(*block_spec[1:], name=block_spec[0]), _Shared(*out_spec[1:], name=out_spec[0])
    try:
        _segment_rows(tracer, block.array, a, b, seg_out.array)
    finally:
        block.close()
        seg_out.close()


def _task_gather(tracer, shared, a, b, local, first, slot):
    gather = {key[7:]: s.array for key, s in shared.items() if key.startswith("gather_")}
    gather["resolution"] = int(round(len(gather["row_of_texel"]) ** 0.5))
    gather.setdefault("face_emit", None)
    _gather_rows(tracer, shared["origins"].array, shared["frame"].array, a, b, local, first,
                 shared["out"].array[slot], gather)


def _task_sky(tracer, shared, a, b, local, first, slot):
    _sky_rows(tracer, shared["origins"].array, shared["frame"].array, a, b, local, first, shared["out"].array[slot])


# The tracing processes' task kinds: (kind, *arguments) -> handler(tracer, shared arrays, *arguments).
# A kind not in the table is an error (the process answers ("error", message) and the pool raises).
TASKS = {"sun": _task_sun, "bisect": _task_bisect, "segments": _task_segments, "gather": _task_gather,
         "sky": _task_sky}


def _worker(conn, specs):
    from viewer.bake.raytrace import OcclusionTracer
    from viewer.threads import single_threaded_blas

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # as it started (_sigint_ignored), whatever happens
    single_threaded_blas().__enter__()  # this process only traces: no spinning BLAS threads
    shared = {key: _Shared(shape, dtype, name=name) for key, (name, shape, dtype) in specs.items()}
    tracer = OcclusionTracer(shared["triangles"].array.reshape(-1, 3, 3))
    warm_s = _warm_gather() if "gather_hits" in shared else 0.0
    conn.send(("ready", warm_s))
    try:
        while True:
            task = conn.recv()
            if task is None:
                break
            tracer.rays, tracer.embree_s = 0, 0.0
            handler = TASKS.get(task[0]) if isinstance(task, tuple) and task else None
            if handler is None:
                conn.send(("error", f"unknown task kind {task[0] if isinstance(task, tuple) and task else task!r}"))
                continue
            handler(tracer, shared, *task[1:])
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
                 workers: int | None = None, gather: dict | None = None, sun_bits: bool = False):
        from viewer.bake.raytrace import OcclusionTracer

        self.workers = cores() if workers is None else workers
        self.tracer = None  # this process's own Embree scene, built only when it traces alone
        self.origins = origins
        self.rays, self.embree_s = 0, 0.0
        self.warm_s = 0.0  # seconds to load the gather's compiled loops as the processes started (the slowest)
        self.note = None
        self._shared, self._conns, self._procs = {}, [], []
        self.out = np.zeros((self.SLOTS, len(origins)), dtype=np.float32)
        self._pending: dict[int, bool] = {}
        # sun_bits: each sun task also keeps each jittered point's visibility bit, in its slot
        # ((SLOTS, T, ceil(M / 8)) uint8; viewer/bake/transitions.py)
        self.sun_bits = None
        if sun_bits:
            from viewer.bake.transitions import bit_bytes

            self.sun_bits = np.zeros((self.SLOTS, len(origins), bit_bytes(origins.shape[1])), dtype=np.uint8)
        self._bisects = []  # bisection tasks in flight (their shared arrays), oldest first
        self._segments: list = []  # submitted segment batches not yet collected (their shared memory)
        # the bounce light's gather (sky rays traced as closest-hit rays, raytrace.gather_free_count):
        # inputs face_uv, row_of_texel, face_emit (or None), rays; outputs hits (atlas texels), back, fronts, emit
        self.gather = None
        self.gathering = False
        if gather is not None:
            t = len(origins)
            self.gather = {"face_uv": np.ascontiguousarray(gather["face_uv"], dtype=np.float32),
                           "row_of_texel": np.ascontiguousarray(gather["row_of_texel"], dtype=np.int32),
                           "hits": np.full((int(gather["rays"]), t), -1, dtype=np.int32),
                           "back": np.zeros(t, dtype=np.int32), "fronts": np.zeros(t, dtype=np.int32)}
            if gather.get("face_twin") is not None:
                self.gather["face_twin"] = np.ascontiguousarray(gather["face_twin"], dtype=np.int32)
            if gather.get("face_emit") is not None:
                self.gather["face_emit"] = np.ascontiguousarray(gather["face_emit"], dtype=np.float32)
                self.gather["emit"] = np.zeros((t, 3), dtype=np.float32)
            for key in ("straddle_bits", "resolve", "resolve_cand", "resolve_texel", "centre", "face_charts", "offset"):
                if gather.get(key) is not None:  # hits on straddling texels (bounce.resolve_tables)
                    self.gather[key] = np.ascontiguousarray(gather[key])
            self.gathering = True
        need = origins.nbytes + np.asarray(triangles, dtype=np.float32).nbytes + self.out.nbytes \
            + (0 if frame is None else frame.nbytes) + (0 if self.sun_bits is None else self.sun_bits.nbytes) \
            + (0 if self.gather is None else sum(a.nbytes for a in self.gather.values()))
        free = shared_memory_free()
        if self.workers > 0 and free is not None and need > 0.8 * free:
            self.note = (f"/dev/shm has {free / 2**20:.0f} MiB free, the helper processes would share "
                         f"{need / 2**20:.0f} MiB: tracing on one core")
            self.workers = 0
        if self.workers <= 0:
            self.workers = 0
            self.tracer = OcclusionTracer(triangles)
            if self.gather is not None:
                self.warm_s = _warm_gather()
            return
        try:
            self._shared = {
                "triangles": _Shared((len(triangles) * 3, 3), np.float32, data=np.asarray(triangles).reshape(-1, 3)),
                "origins": _Shared(origins.shape, np.float32, data=origins),
                "out": _Shared(self.out.shape, np.float32),
            }
            if frame is not None:
                self._shared["frame"] = _Shared(frame.shape, np.float32, data=frame)
            if self.sun_bits is not None:
                self._shared["sunbits"] = _Shared(self.sun_bits.shape, np.uint8)
                self.sun_bits = self._shared["sunbits"].array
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
            if self.gather is not None:  # the operator's loops (bounce.build_operator), while the helpers start
                self.warm_s = _warm_gather()
            for conn in self._conns:  # started and holding their Embree scenes (and the gather's compiled
                reply = conn.recv()  # loops): not timed as tracing
                if not isinstance(reply, tuple) or reply[0] != "ready":
                    raise RuntimeError("a tracing process did not start")
                self.warm_s = max(self.warm_s, float(reply[1]))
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
            reply = conn.recv()
            if reply[0] == "error":
                raise RuntimeError(f"a tracing process refused a task: {reply[1]}")
            worker_rays, worker_s = reply
            rays += worker_rays
            embree_s += worker_s
        self._count(int(rays), embree_s, len(self._conns))

    def submit_sun(self, rows, direction: np.ndarray, slot: int) -> None:
        """Start tracing the sun visibility of the texels in the row ranges ``rows`` into ``slot``
        (and, in a pool with sun_bits, each point's bit into sun_bits[slot]; 0 outside ``rows``)."""
        if slot in self._pending:
            raise RuntimeError(f"slot {slot} still holds a result nobody collected")
        if self._bisects:
            raise RuntimeError("a bisection is in flight: collect it first")
        direction = np.asarray(direction, dtype=np.float32)
        self.out[slot] = 0.0
        bits = None
        if self.sun_bits is not None:
            bits = self.sun_bits[slot]
            bits[...] = 0
        rows = list(rows)
        if not self._conns:
            self.tracer.rays, self.tracer.embree_s = 0, 0.0
            _sun_rows(self.tracer, self.origins, rows, direction, self.out[slot], bits)
            self._count(self.tracer.rays, self.tracer.embree_s, 1)
        else:
            for conn, share in zip(self._conns, _split(rows, len(self._conns))):
                conn.send(("sun", share, direction, slot))
        self._pending[slot] = True

    def submit_bisect(self, point, before, lo, hi, steps, yaw_deg: float) -> None:
        """Start the transition search's bisection of K point switches (transitions.bisect_switches:
        point (K,) flat indices into origins (T, M, 3), before (K,) bool, lo, hi (K,) phases, steps
        (K,)); the helpers share them in contiguous runs. ``collect_bisect`` returns the phases, oldest
        first; no sun task may be submitted while one is in flight."""
        if self._pending:
            raise RuntimeError("a sun task is in flight: collect it first")
        k = len(point)
        data = {"point": (np.int64, point), "before": (np.bool_, before), "lo": (np.float64, lo),
                "hi": (np.float64, hi), "steps": (np.int16, steps)}
        if not self._conns:
            from viewer.bake.transitions import bisect_switches

            self.tracer.rays, self.tracer.embree_s = 0, 0.0
            x = {key: np.ascontiguousarray(v, dtype=dt) for key, (dt, v) in data.items()}
            switch = bisect_switches(self.tracer, self.origins.reshape(-1, 3), x["point"], x["before"], x["lo"],
                                     x["hi"], x["steps"], yaw_deg)
            self._count(self.tracer.rays, self.tracer.embree_s, 1)
            self._bisects.append(switch)
            return
        arrays = {}
        try:
            for key, (dt, v) in data.items():
                arrays[key] = _Shared((k,), dt, data=v)
            arrays["switch"] = _Shared((k,), np.float64)
        except BaseException:
            for a in arrays.values():
                a.close(unlink=True)
            raise
        specs = {key: a.spec for key, a in arrays.items()}
        bounds = np.linspace(0, k, len(self._conns) + 1).astype(int)
        for conn, a, b in zip(self._conns, bounds[:-1], bounds[1:]):
            conn.send(("bisect", specs, int(a), int(b), float(yaw_deg)))
        self._bisects.append(arrays)

    def collect_bisect(self) -> np.ndarray:
        """(K,) float64: the switch phases of the oldest bisection in flight."""
        if not self._bisects:
            raise RuntimeError("no bisection in flight")
        arrays = self._bisects.pop(0)
        if not self._conns:
            return arrays
        try:
            self._gather()
            return arrays["switch"].array.copy()
        finally:
            for a in arrays.values():
                a.close(unlink=True)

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

    def submit_segments(self, origins: np.ndarray, directions: np.ndarray, lengths: np.ndarray):
        """Start tracing the occlusion of segments (origin, unit direction, length), split over the
        processes; returns a handle for collect_segments. Batches are collected in the order they were
        submitted (the helpers answer in order); in this process alone one is traced at once."""
        n = len(origins)
        if not self._conns:
            tracer = self.tracer
            tracer.rays, tracer.embree_s = 0, 0.0
            blocked = tracer.segments_occluded(np.ascontiguousarray(origins, dtype=np.float32),
                                               np.ascontiguousarray(directions, dtype=np.float32),
                                               np.ascontiguousarray(lengths, dtype=np.float32))
            self._count(tracer.rays, tracer.embree_s, 1)
            return blocked
        block = _Shared((max(n, 1), 7), np.float32)
        out = _Shared((max(n, 1),), np.uint8)
        try:
            block.array[:n, 0:3], block.array[:n, 3:6], block.array[:n, 6] = origins, directions, lengths
            bounds = np.linspace(0, n, len(self._conns) + 1).astype(int)
            for conn, a, b in zip(self._conns, bounds[:-1], bounds[1:]):
                conn.send(("segments", block.spec, out.spec, int(a), int(b)))
        except BaseException:
            block.close(unlink=True)
            out.close(unlink=True)
            raise
        handle = (block, out, n)
        self._segments.append(handle)
        return handle

    def collect_segments(self, handle) -> np.ndarray:
        """(n,) bool of a submit_segments batch: True where the segment is occluded."""
        if isinstance(handle, np.ndarray):
            return handle
        block, out, n = handle
        if not self._segments or self._segments[0] is not handle:
            raise RuntimeError("segment batches must be collected in the order they were submitted")
        self._segments.pop(0)
        try:
            self._gather()
            return out.array[:n].astype(bool)
        finally:
            block.close(unlink=True)
            out.close(unlink=True)

    def segments_occluded(self, origins: np.ndarray, directions: np.ndarray, lengths: np.ndarray) -> np.ndarray:
        """(n,) bool: is each segment (origin, unit direction, length) occluded."""
        return self.collect_segments(self.submit_segments(origins, directions, lengths))

    def gather_result(self, copy: bool = True) -> dict:
        """The gather's outputs (hits (M, T), back (T,), fronts (T,) the hits recorded per texel, emit
        (T, 3) where there is emission): copies,
        or with ``copy=False`` the pool's own arrays (in shared memory: valid until the pool closes)."""
        return {k: np.array(self.gather[k]) if copy else self.gather[k]
                for k in ("hits", "back", "fronts", "emit") if k in self.gather}

    def close(self) -> None:
        for arrays in self._bisects:
            if isinstance(arrays, dict):
                for a in arrays.values():
                    a.close(unlink=True)
        self._bisects = []
        for block, out, _ in self._segments:  # batches nobody collected (an error on the way)
            block.close(unlink=True)
            out.close(unlink=True)
        self._segments = []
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
        self.origins = self.out = self.sun_bits = None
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
