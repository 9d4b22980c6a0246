"""`sunvis`'s keyframes built on the CPU (viewer/render/modes/sunvis.py, on software rasterizers).

A keyframe holds, per lightmap texel, the smooth part of the light (the sky and the bounce light)
at a keyframe phase as its square root in RGB (gamma 2, shaders/include/sunvis_light.glsl) and
V_sun at the frame's phase in alpha. On a GPU both are rendered into the keyframe texture (the
smooth part by a full-screen pass, V by a copy pass from an R8 upload). On llvmpipe a render pass
into a texture that the same frame's scene pass then samples cost about 6 ms a frame at
1920x1080 however few rows it touched (interleaved runs, tests nothing of it; a finish after the
pass cut it to 2.3 ms), while uploading the same rows as RGBA with ``texture.write`` cost nothing
measurable and a whole 1024^2 keyframe about 2 ms. So there the mode keeps each keyframe in
memory too, builds the smooth part here, writes V into the alpha bytes, and uploads rows: the
frame has no pass but the scene's.

``smooth_rows`` is the smooth pass's sum, texel for texel, in float32: for texel (x, y) of tile t
and channel c,

    light = (lo[c] + step[c] (bias[t] + sum_k weight[t, k] q_k[c])) + sky_rgb[c] V_sky

clamped to [0, 1], stored as round(sqrt(light) 255). One keyframe of thesis-room at 1024^2 (K = 4)
takes about 15 ms on one core here (llvmpipe's smooth pass: 21-24 ms on two), a band of rows per
frame like the pass was (viewer/render/keyframes.py), split over the cores (the rasterizer's
threads wait for the scene meanwhile).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, nogil=True, boundscheck=False)
def smooth_rows(codes, sky, table, tiles, lo, step, sky_rgb, row0, row1, out, scratch):  # pragma: no cover - compiled
    """Rows [row0, row1) of a keyframe's smooth part into out (H, 4 W) uint8 (RGBA texels; the
    alpha bytes are left as they are). codes (K, H, 3 W) uint8 the rest's layers; sky (H, W)
    float32 V_sky; table (tiles^2, K + 1) float32 per tile the K weights (of codes 0..255) and the
    bias, in codes; lo, step (3,) float32 the rest's linear light of code 0 and per code; sky_rgb
    (3,) float32 the sky's factor at the keyframe's phase; scratch (4, 3 W) float32. The rest's sum
    runs over a tile's bytes of a row with the tile's weights held (K = 4, the default, unrolled:
    half the time of a loop over the layers)."""
    k_layers, h, n = codes.shape
    w = n // 3
    rest, lo_p, st_p, sr_p = scratch[0], scratch[1], scratch[2], scratch[3]
    for i in range(n):
        lo_p[i] = lo[i % 3]
        st_p[i] = step[i % 3]
        sr_p[i] = sky_rgb[i % 3]
    for y in range(row0, row1):
        ty = (y * tiles) // h
        for tc in range(tiles):  # texels x of tile column tc: (x tiles) // w == tc, as the shaders have it
            t = ty * tiles + tc
            i0, i1 = 3 * ((tc * w + tiles - 1) // tiles), 3 * (((tc + 1) * w + tiles - 1) // tiles)
            b = table[t, k_layers]
            if k_layers == 4:
                w0, w1, w2, w3 = table[t, 0], table[t, 1], table[t, 2], table[t, 3]
                c0, c1, c2, c3 = codes[0, y], codes[1, y], codes[2, y], codes[3, y]
                for i in range(i0, i1):
                    q = b + w0 * np.float32(c0[i]) + w1 * np.float32(c1[i]) + w2 * np.float32(c2[i]) \
                        + w3 * np.float32(c3[i])
                    rest[i] = lo_p[i] + q * st_p[i]
            else:
                for i in range(i0, i1):
                    q = b
                    for k in range(k_layers):
                        q += table[t, k] * np.float32(codes[k, y, i])
                    rest[i] = lo_p[i] + q * st_p[i]
        srow, orow = sky[y], out[y]
        for x in range(w):
            v = srow[x]
            for c in range(3):
                i = 3 * x + c
                light = min(max(rest[i] + sr_p[i] * v, np.float32(0.0)), np.float32(1.0))
                orow[4 * x + c] = np.uint8(np.sqrt(light) * np.float32(255.0) + np.float32(0.5))


def smooth_reference(codes, sky, table, tiles, lo, step, sky_rgb) -> np.ndarray:
    """``smooth_rows`` in numpy for every row, (H, W, 3) uint8 (tests/codec/test_sunvis.py)."""
    k, h, n = codes.shape
    w = n // 3
    ty, tx = (np.arange(h) * tiles) // h, (np.arange(w) * tiles) // w
    tid = ty[:, None] * tiles + tx[None, :]
    q = codes.reshape(k, h, w, 3).astype(np.float64)
    rest = table[tid, k][:, :, None] + np.einsum("khwc,hwk->hwc", q, table[tid, :k].astype(np.float64))
    light = np.clip(lo + rest * step + sky_rgb * sky[:, :, None].astype(np.float64), 0.0, 1.0)
    return np.floor(np.sqrt(light) * 255.0 + 0.5).astype(np.uint8)


def warm() -> None:
    """Compile (or load from numba's cache) ``smooth_rows`` for the types the mode passes."""
    f3 = np.zeros(3, np.float32)
    smooth_rows(np.zeros((1, 1, 3), np.uint8), np.zeros((1, 1), np.float32), np.zeros((1, 2), np.float32), 1,
                f3, f3, f3, 0, 1, np.zeros((1, 4), np.uint8), np.zeros((4, 3), np.float32))
