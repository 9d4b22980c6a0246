"""Codec ``sunvis``: the light split the way the bake makes it, each part coded by what
it is.

* direct = SUN_RGB max(N . s(p), 0) V_sun(texel, p), evaluated at the exact phase: s(p) analytic
  (viewer/light.py), N the texel's baked normal, V_sun from the bake's sun-visibility transitions
  (viewer/bake/transitions.py: the value at p = 0 and ramps found by bisection between samples),
  so shadow edges are as sharp as the bake's and in the right place at any phase, and the sun sets
  and rises analytically (no blend across the wrap);
* sky = sky_strength SKY_RGB V_sky sky_scale(p), analytic with the baked V_sky;
* the rest (bounce light and emission: smooth in time and space) in linear light, the samples'
  linear value minus the two analytic terms at each sample, coded with few per-tile principal
  components (viewer/codec/pca.py) over an affine 8-bit range.

The light at a phase is the sum in linear light, encoded to the samples' sRGB codes. It needs the
bake's normals, sky visibility and transitions: a bake made elsewhere (``--bake-file`` without the
``sunvis_*`` keys) cannot use it (``pca`` can).

Memory (``bytes_for_atlas``) counts what a GPU layout needs per texel: V at p = 0 (1 byte), the
ramps' offset and count packed in 4 bytes, each ramp's start and end as 16-bit phases and its
delta (5 bytes), the normal (4 bytes, octahedral 16-bit), V_sky (1 byte), and the rest's layers
and tables; the file keeps the bake's own wider types.
"""

from __future__ import annotations

import numpy as np

from viewer import constants
from viewer.codec import pca
from viewer.codec.base import VALUE_RANGE, PerPhaseDecoded, ReportRow, TemporalCodec
from viewer.errors import UserError
from viewer.light import SunLight, light_from_meta

DEFAULT_K = 4  # layers of the rest (bounce light); measured on thesis-room, docs/quality.md
TRANSITION_KEYS = ("sunvis_v0", "sunvis_offset", "sunvis_count", "sunvis_start", "sunvis_end", "sunvis_delta")
REST_KEYS = ("coeffs", "basis", "mean", "offset", "step")
GPU_BYTES_PER_TEXEL = 1 + 4 + 4 + 1  # v0, packed offset/count, octahedral normal, V_sky
GPU_BYTES_PER_RAMP = 5  # start, end (uint16 phases), delta (int8)


def lighting(meta: dict) -> SunLight:
    """The analytic terms' light, from the bake's meta (so a bake made with other constants is
    rebuilt with its own)."""
    return light_from_meta(meta)


def analytic(light: SunLight, normal: np.ndarray, sky: np.ndarray, visibility: np.ndarray, phase: float) -> np.ndarray:
    """(X, 3) float32 linear light of the direct sun and the sky at ``phase`` for texels with normals
    (X, 3), V_sky (X,) and V_sun (X,), as the bake computes them (float32, viewer/bake/__init__.py)."""
    s = light.direction(float(phase)).astype(np.float32)
    ndotl = np.maximum(normal.astype(np.float32) @ s, np.float32(0.0))
    scale = np.float32(light.sky_scale(float(phase)))
    out = (ndotl * visibility)[:, None] * light.sun_rgb_f32
    out += (np.float32(light.sky_strength) * scale * sky)[:, None] * light.sky_rgb_f32
    return out


def _transitions(meta, arrays):
    from viewer.signal import transitions

    return transitions.load({"sunvis": {"points": meta["points"]}}, arrays, "the encoding")


class SunvisDecoded(PerPhaseDecoded):
    def __init__(self, meta, arrays, texels=None):
        from viewer.signal import transitions

        self.meta, self.arrays = meta, arrays
        h, w = int(meta["H"]), int(meta["W"])
        self.consts = lighting(meta)
        self.vis = _transitions(meta, arrays)
        self.texels = np.arange(h * w) if texels is None else np.asarray(texels)
        self.shape = (h, w) if texels is None else (len(self.texels),)
        self.normal = arrays["normal"].reshape(-1, 3)[self.texels].astype(np.float32)
        self.sky = arrays["sky_visibility"].reshape(-1)[self.texels].astype(np.float32)
        rest = {k: arrays["rest_" + k] for k in REST_KEYS}
        q = rest["coeffs"].reshape(rest["coeffs"].shape[0], -1, 3)[:, self.texels]
        self.rest_q = np.ascontiguousarray(q.transpose(1, 2, 0), dtype=np.float32)  # (X, 3, K)
        self.rest_tables = {k: rest[k] for k in REST_KEYS[1:]}
        self.tid = pca.tile_index(h, w, int(meta["tiles"])).reshape(-1)[self.texels]
        self.lo, self.hi = np.asarray(meta["rest_lo"], np.float32), np.asarray(meta["rest_hi"], np.float32)
        self.n = int(meta["N"])
        self._transitions = transitions

    def restrict(self, texels):
        return SunvisDecoded(self.meta, self.arrays, np.asarray(texels))

    def rest(self, phase: float) -> np.ndarray:
        """(X, 3) float32 linear light of the rest (bounce light, emission) at ``phase``."""
        codes = pca.rebuild_texels(self.rest_q, self.tid, self.rest_tables, float(phase) * self.n)
        return self.lo + codes * ((self.hi - self.lo) / np.float32(pca.LEVELS))

    def visibility(self, phase: float) -> np.ndarray:
        """(X,) float32 V_sun at ``phase``, from the transitions."""
        return self._transitions.sun_visibility_at(self.vis, float(phase)).reshape(-1)[self.texels]

    def linear(self, phase: float) -> np.ndarray:
        v = self.visibility(phase)
        return analytic(self.consts, self.normal, self.sky, v, phase) + self.rest(phase)

    def one(self, phase: float) -> np.ndarray:
        from viewer.color import srgb_oetf

        light = np.clip(self.linear(phase), 0.0, 1.0)
        out = (srgb_oetf(light) * np.float32(255.0)).astype(np.float32)
        np.clip(out, *VALUE_RANGE, out=out)
        return out.reshape(self.shape + (3,))


class SunvisCodec(TemporalCodec):
    name = "sunvis"
    version = 2
    transform = "sun-visibility+pca-rest"
    rule = "per-texel"
    needs = ("samples", "mask", "uv", "normal", "sky_visibility", *TRANSITION_KEYS)

    def options(self, n, K=None, quantizer=None, prefilter=None, tiles=None):
        k = min(DEFAULT_K, n) if K is None else K
        tiles = constants.SUNVIS_TILES if tiles is None else tiles
        if not isinstance(k, (int, np.integer)) or isinstance(k, bool) or not 1 <= k <= n:
            raise UserError(f"--coeffs (the sunvis codec's layers of bounce light) must be in [1, N] = [1, {n}], got {k}")
        if not isinstance(tiles, (int, np.integer)) or isinstance(tiles, bool) or not 1 <= tiles <= 256:
            raise UserError(f"the sunvis codec's tiles per side must be in [1, 256], got {tiles}")
        if quantizer not in (None, "affine8"):
            raise UserError(f"the sunvis codec stores its bounce light with affine8, not {quantizer!r}")
        if prefilter not in (None, "none"):
            raise UserError(f"the sunvis codec takes no prefilter (got {prefilter!r})")
        return {"K": int(k), "quantizer": "affine8", "prefilter": "none", "tiles": int(tiles)}

    def describe(self, options):
        return (f"sun visibility transitions + bounce light in K = {options['K']} per-tile layers "
                f"({options['tiles']}x{options['tiles']} tiles)")

    def cache_tag(self, options):
        return f"k{options['K']}-t{options['tiles']}"

    def memory_bytes(self, n, h, w, options):
        texels = h * w
        return 150 * 2**20 + texels * (3 * n + 57) + texels * 3 * n * 6 + texels * 3 * options["K"] * 5

    def encode(self, bake_meta, bake_arrays, options, progress=None):
        from viewer.signal import transitions
        from viewer.color import decode_u8

        samples = bake_arrays["samples"]
        n, h, w = samples.shape[:3]
        options = self.options(n, K=options.get("K"), quantizer=options.get("quantizer"),
                               prefilter=options.get("prefilter"), tiles=options.get("tiles"))
        if not isinstance(bake_meta.get("sunvis"), dict):
            raise UserError("the bake has no sun-visibility transitions (meta.sunvis): bake it again with dynlight")
        consts = lighting(bake_meta)
        points = int(bake_meta["sunvis"]["points"])
        vis = transitions.load(bake_meta, bake_arrays, "the bake")
        normal = bake_arrays["normal"].reshape(-1, 3).astype(np.float32)
        sky = bake_arrays["sky_visibility"].reshape(-1).astype(np.float32)
        covered = bake_arrays["mask"].reshape(-1).astype(bool)

        def raw_rest_at(i):  # the sample's linear light minus the analytic terms, and where it is clipped
            phase = i / n
            v = transitions.sun_visibility_at(vis, phase).reshape(-1)
            codes = samples[i].reshape(-1, 3)
            return decode_u8(codes) - analytic(consts, normal, sky, v, phase), codes == VALUE_RANGE[1]

        # A sample clipped at code 255 holds at least 1.0 linear, so its raw rest 1 - analytic is
        # only a lower bound, and it falls wherever the sun comes in: a moving shadow edge on a
        # surface that the sun plus the rest overexposes (the Cornell box under its lamp). Coding
        # that edge into the smooth rest leaves a dark line between samples, where V_sun has moved
        # on and the rest has not. A clipped sample's rest is instead the texel's largest raw rest
        # (per channel): still at least the bound, so the sum still clips to 1.0 at that sample, and
        # constant over the clipped run, so that the rest holds no edge there.
        # One pass for the ceiling and, with it, the range of the rest as coded (the rest of one sample
        # in memory at a time: all of it as float32 would be 12 bytes a texel and sample, 1.5 GiB at
        # 1024^2 x 128): over a texel's samples the coded rest is at most its ceiling (reached where a
        # sample is clipped, or at its largest unclipped one), and at least the smaller of its smallest
        # unclipped rest and, where a sample is clipped, the ceiling.
        ceiling = np.full((h * w, 3), -np.inf, np.float32)
        floor = np.full((h * w, 3), np.inf, np.float32)  # the smallest unclipped raw rest
        any_clipped = np.zeros((h * w, 3), bool)
        for i in range(n):
            r, clipped = raw_rest_at(i)
            np.maximum(ceiling, r, out=ceiling)
            np.minimum(floor, np.where(clipped, np.float32(np.inf), r), out=floor)
            any_clipped |= clipped

        def rest_at(i):  # the rest at sample i: exact where the sample is not clipped
            r, clipped = raw_rest_at(i)
            return np.where(clipped, ceiling, r)

        if covered.any():
            lo = np.where(any_clipped, np.minimum(floor, ceiling), floor)[covered].min(axis=0)
            hi = ceiling[covered].max(axis=0)
        else:
            lo, hi = np.zeros(3, np.float32), np.ones(3, np.float32)
        hi = np.where(hi > lo, hi, lo + 1e-6).astype(np.float32)
        codes = np.empty((n, h * w, 3), np.uint8)
        for i in range(n):
            codes[i] = np.clip(np.rint((rest_at(i) - lo) / (hi - lo) * np.float32(pca.LEVELS)), 0, pca.LEVELS)
        fitted = pca.fit(codes.reshape(n, h, w, 3), bake_arrays["mask"], options["K"], options["tiles"])
        if progress is not None:
            progress(h)
        arrays = {"rest_" + k: v for k, v in fitted.items()}
        arrays.update({k: np.asarray(bake_arrays[k]) for k in TRANSITION_KEYS})
        arrays["normal"] = np.asarray(bake_arrays["normal"], np.float32)
        arrays["sky_visibility"] = np.asarray(bake_arrays["sky_visibility"], np.float32)
        meta = {"transform": self.transform, "quantizer": "affine8", "prefilter": "none", "N": int(n),
                "K": int(options["K"]), "H": int(h), "W": int(w), "tiles": int(options["tiles"]), "center": 0.0,
                "value_range": [0, 255], "clipped": 0, "points": points,
                "rest_lo": [float(x) for x in lo], "rest_hi": [float(x) for x in hi],
                **consts.file_meta()}
        return meta, arrays

    def expect(self, path, meta, headers):
        if meta.get("transform") != self.transform:
            raise UserError(f"encoded file {path} uses transform {meta.get('transform')!r}; the sunvis codec uses "
                            f"{self.transform!r}")
        for key in ("N", "K", "H", "W", "tiles", "points"):
            v = meta.get(key)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise UserError(f"encoded file {path}: meta {key!r} must be a positive integer, got {v!r}")
        for key in ("rest_lo", "rest_hi"):
            v = meta.get(key)
            if not isinstance(v, list) or len(v) != 3 or not all(isinstance(x, (int, float)) for x in v):
                raise UserError(f"encoded file {path}: meta {key!r} must be 3 numbers")
        n, k, h, w, t = meta["N"], meta["K"], meta["H"], meta["W"], meta["tiles"] ** 2
        want = {"rest_coeffs": (np.uint8, (k, h, w, 3)), "rest_basis": (np.float16, (t, n, k)),
                "rest_mean": (np.float16, (t, n)), "rest_offset": (np.float32, (t, k)),
                "rest_step": (np.float32, (t, k)), "normal": (np.float32, (h, w, 3)),
                "sky_visibility": (np.float32, (h, w))}
        for name, (dtype, shape) in want.items():
            a = headers.get(name)
            if a is None or a.dtype != dtype or tuple(a.shape) != shape:
                raise UserError(f"encoded file {path}: the sunvis codec needs {name!r} {np.dtype(dtype)}{list(shape)}")
        from viewer.signal import transitions

        return [*want, *transitions.expect(path, {"sunvis": {"points": meta["points"]}}, headers, h, w)]

    def check_values(self, path, meta, arrays):
        from viewer.signal import transitions

        for name in ("rest_basis", "rest_mean", "rest_offset", "rest_step", "normal", "sky_visibility"):
            if not np.isfinite(arrays[name]).all():
                raise UserError(f"encoded file {path}: {name!r} holds non-finite values")
        transitions.check_values(path, {"sunvis": {"points": meta["points"]}}, arrays)

    def decode(self, meta, arrays):
        return SunvisDecoded(meta, arrays)

    def bytes_for_atlas(self, meta, arrays, h, w):
        scale = (h * w) / (int(meta["H"]) * int(meta["W"]))
        ramps = len(arrays["sunvis_start"]) * scale
        tables = sum(arrays["rest_" + k].nbytes for k in REST_KEYS[1:])
        return int(round(h * w * (GPU_BYTES_PER_TEXEL + 3 * int(meta["K"])) + ramps * GPU_BYTES_PER_RAMP + tables))

    def stored_bytes(self, arrays):
        return int(sum(a.nbytes for k, a in arrays.items() if k not in ("mask", "uv")))

    def report_rows(self, n):
        rows = [ReportRow(f"sunvis-{k}", {"K": k}, notes="transitions + analytic sun and sky, rest in per-tile PCA "
                          f"({constants.SUNVIS_TILES}^2 tiles)") for k in (2, 4, 8)]
        return rows + [ReportRow("sunvis-4/t32", {"K": 4, "tiles": 32}, notes="as sunvis-4 with 32^2 tiles (the "
                                 "previous default)")]


CODEC = SunvisCodec()
