"""Codec ``pca``: principal components along time, one basis per atlas tile (clustered PCA,
viewer/codec/pca.py for the maths). Works on any bake's samples, including images baked
elsewhere (``--bake-file``): it needs nothing but the samples.

Stored: ``coeffs`` (K, H, W, 3) uint8, the K coefficients of every texel channel in its tile's
basis, quantized per tile and layer (``offset``, ``step`` (tiles^2, K) float32); ``basis``
(tiles^2, N, K) and ``mean`` (tiles^2, N) float16. The light at a phase is, per tile, K weights
and a bias (the basis rows interpolated at the fractional sample index, extrapolated past the
last sample), so it is linear in the layers like the DCT, with weights that change from tile to
tile: the rule is the codec's own (``per-texel`` in viewer/codec/base.py's terms) and its shader
reads the tile's weights from a small texture.
"""

from __future__ import annotations

import numpy as np

from viewer import constants
from viewer.codec import pca
from viewer.codec.base import VALUE_RANGE, PerPhaseDecoded, ReportRow, TemporalCodec
from viewer.errors import UserError

DEFAULT_K = 16  # layers; measured on thesis-room (docs/quality.md): 16 per-tile layers rebuild the
#                 samples to 59 dB at 1024^2, the light between samples is then lerp's


class PcaDecoded(PerPhaseDecoded):
    def __init__(self, meta, arrays, texels=None):
        self.meta, self.arrays = meta, arrays
        k, h, w, _ = arrays["coeffs"].shape
        tid = pca.tile_index(h, w, int(meta["tiles"])).reshape(-1)
        q = arrays["coeffs"].reshape(k, h * w, 3)
        if texels is None:
            self.shape = (h, w)
        else:
            self.shape = (len(texels),)
            q, tid = q[:, texels], tid[texels]
        self.q = np.ascontiguousarray(q.transpose(1, 2, 0), dtype=np.float32)  # (X, 3, K)
        self.tid = tid
        self.n = int(meta["N"])

    def restrict(self, texels):
        return PcaDecoded(self.meta, self.arrays, np.asarray(texels))

    def one(self, phase: float) -> np.ndarray:
        out = pca.rebuild_texels(self.q, self.tid, self.arrays, float(phase) * self.n)
        np.clip(out, *VALUE_RANGE, out=out)
        return out.reshape(self.shape + (3,))


class PcaCodec(TemporalCodec):
    name = "pca"
    version = 1
    transform = "pca-tiles"
    rule = "per-texel"  # linear in the layers, with each tile's own weights (its own shader)
    needs = ("samples", "mask", "uv")

    def options(self, n, K=None, quantizer=None, prefilter=None, tiles=None):
        k = min(DEFAULT_K, n) if K is None else K
        tiles = constants.PCA_TILES if tiles is None else tiles
        if not isinstance(tiles, (int, np.integer)) or isinstance(tiles, bool) or not 1 <= tiles <= 256:
            raise UserError(f"the pca codec's tiles per side must be in [1, 256], got {tiles}")
        if not isinstance(k, (int, np.integer)) or isinstance(k, bool) or not 1 <= k <= n:
            raise UserError(f"--coeffs (the pca codec's layers) must be in [1, N] = [1, {n}], got {k}")
        if quantizer not in (None, "affine8"):
            raise UserError(f"the pca codec quantizes its layers per tile with affine8, not {quantizer!r}")
        if prefilter not in (None, "none"):
            raise UserError(f"the pca codec takes no prefilter (got {prefilter!r})")
        return {"K": int(k), "quantizer": "affine8", "prefilter": "none", "tiles": int(tiles)}

    def describe(self, options):
        return f"K = {options['K']} per tile, {options['tiles']}x{options['tiles']} tiles, affine8"

    def cache_tag(self, options):
        return f"k{options['K']}-t{options['tiles']}"

    def memory_bytes(self, n, h, w, options):
        texels = h * w
        # the bake read in full, the samples gathered tile by tile (a uint8 copy), the layers
        return 150 * 2**20 + texels * (3 * n + 45) + texels * 3 * n + texels * 3 * options["K"] * 5

    def encode(self, bake_meta, bake_arrays, options, progress=None):
        samples = bake_arrays["samples"]
        n, h, w = samples.shape[:3]
        options = self.options(n, K=options.get("K"), quantizer=options.get("quantizer"),
                               prefilter=options.get("prefilter"), tiles=options.get("tiles"))
        tiles = int(options["tiles"])
        rows_done = [0]

        def tick(_):  # fit() counts tiles; the encoder's bar counts rows
            rows_done[0] += 1
            if progress is not None and rows_done[0] % tiles == 0:
                progress(h // tiles)

        arrays = pca.fit(samples, bake_arrays["mask"], options["K"], tiles, progress=tick)
        if progress is not None and h % tiles:
            progress(h % tiles)
        meta = {"transform": self.transform, "quantizer": "affine8", "prefilter": "none", "N": int(n),
                "K": int(options["K"]), "H": int(h), "W": int(w), "tiles": tiles, "center": 0.0,
                "value_range": [0, 255], "clipped": 0}
        return meta, arrays

    def expect(self, path, meta, headers):
        if meta.get("transform") != self.transform:
            raise UserError(f"encoded file {path} uses transform {meta.get('transform')!r}; the pca codec uses "
                            f"{self.transform!r}")
        n, k, tiles = meta.get("N"), meta.get("K"), meta.get("tiles")
        if not all(isinstance(v, int) and not isinstance(v, bool) for v in (n, k, tiles)) or not 1 <= k <= n \
                or tiles < 1:
            raise UserError(f"encoded file {path} has N = {n!r}, K = {k!r}, tiles = {tiles!r}; need integers with "
                            "1 <= K <= N and tiles >= 1")
        coeffs = headers.get("coeffs")
        if coeffs is None or len(coeffs.shape) != 4 or coeffs.shape[0] != k or coeffs.shape[3] != 3 \
                or coeffs.dtype != np.uint8:
            raise UserError(f"encoded file {path}: 'coeffs' must be uint8 [K={k}, H, W, 3]")
        h, w = coeffs.shape[1:3]
        if (meta.get("H"), meta.get("W")) != (h, w) or h < tiles or w < tiles:
            raise UserError(f"encoded file {path}: meta says {meta.get('H')}x{meta.get('W')}, coeffs are {h}x{w} "
                            f"({tiles} tiles a side)")
        t = tiles * tiles
        want = {"basis": (np.float16, (t, n, k)), "mean": (np.float16, (t, n)),
                "offset": (np.float32, (t, k)), "step": (np.float32, (t, k))}
        for name, (dtype, shape) in want.items():
            a = headers.get(name)
            if a is None or a.dtype != dtype or tuple(a.shape) != shape:
                raise UserError(f"encoded file {path}: the pca codec needs {name!r} {np.dtype(dtype)}{list(shape)}")
        return ["coeffs", *want]

    def check_values(self, path, meta, arrays):
        for name in ("basis", "mean", "offset", "step"):
            if not np.isfinite(arrays[name]).all():
                raise UserError(f"encoded file {path}: {name!r} holds non-finite values")

    def decode(self, meta, arrays):
        return PcaDecoded(meta, arrays)

    def stored_bytes(self, arrays):
        return pca.stored_bytes(arrays)

    def bytes_for_atlas(self, meta, arrays, h, w):
        """The layers scale with the atlas; the tiles (and their tables) are a fixed count a side."""
        layers = int(meta["K"]) * h * w * 3
        return layers + pca.stored_bytes(arrays) - arrays["coeffs"].nbytes

    def report_rows(self, n):
        return [ReportRow(f"pca-{k}", {"K": k}, notes=f"{constants.PCA_TILES}x{constants.PCA_TILES} tiles, affine8")
                for k in (8, 16, 32)] + [ReportRow("pca-32/global", {"K": 32, "tiles": 1}, notes="one basis, affine8")]


CODEC = PcaCodec()
