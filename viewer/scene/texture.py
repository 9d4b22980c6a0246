"""Texture sampling on the CPU, as a GPU samples: sRGB decoded before filtering, glTF wrap modes
applied to texel indices, bilinear filtering from a box-filtered mip chain.

Used by the bake for the per-texel albedo of the lightmap atlas (each lightmap texel averages
the base colour over its jittered surface points, texel_albedo), so the bake sees the same albedo
as the viewer's fragments, and for the per-texel emission (emissiveFactor x emissiveTexture,
texel_emission; glTF's emissive textures are sRGB-encoded too).
"""

from __future__ import annotations

import numpy as np

from viewer.color import decode_u8


def wrap_index(i: np.ndarray, size: int, mode: str) -> np.ndarray:
    """Integer texel indices -> indices inside [0, size) for a glTF wrap mode."""
    if mode == "repeat":
        return np.mod(i, size)
    if mode == "mirror":  # period 2 * size: 0 .. size-1, then size-1 .. 0
        j = np.mod(i, 2 * size)
        return np.where(j >= size, 2 * size - 1 - j, j)
    return np.clip(i, 0, size - 1)


class MipChain:
    """Linear-light RGB mip levels of one image: level 0 is the image, each next one a 2x2 box average.

    float32 RGB, about 16 bytes per pixel of the image with its mips (268 MB for a 4096^2 one):
    the bake builds one at a time (texel_albedo)."""

    def __init__(self, pixels: np.ndarray):
        level = decode_u8(pixels[..., :3])
        self.levels = [level]
        while max(level.shape[:2]) > 1:
            h, w = level.shape[:2]
            if h % 2 or w % 2:  # replicate the last row / column so odd sizes halve evenly
                level = np.pad(level, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
            level = 0.25 * (level[0::2, 0::2] + level[1::2, 0::2] + level[0::2, 1::2] + level[1::2, 1::2])
            self.levels.append(level.astype(np.float32))

    def sample(self, uv: np.ndarray, wrap: tuple, lod: np.ndarray | None = None, nearest: bool = False) -> np.ndarray:
        """Bilinear (or nearest) samples at ``uv`` (n, 2) in glTF convention -> (n, 3) linear RGB.

        ``lod`` (n,) float: the mip level of each sample (rounded to the nearest level).
        """
        uv = np.asarray(uv, dtype=np.float64)
        out = np.empty((len(uv), 3), dtype=np.float32)
        levels = np.zeros(len(uv), dtype=np.int64) if lod is None else \
            np.clip(np.rint(lod), 0, len(self.levels) - 1).astype(np.int64)
        for level in np.unique(levels):
            sel = np.flatnonzero(levels == level)
            img = self.levels[level]
            h, w = img.shape[:2]
            x = uv[sel, 0] * w - 0.5
            y = uv[sel, 1] * h - 0.5
            if nearest:
                xi = wrap_index(np.floor(x + 0.5).astype(np.int64), w, wrap[0])
                yi = wrap_index(np.floor(y + 0.5).astype(np.int64), h, wrap[1])
                out[sel] = img[yi, xi]
                continue
            x0, y0 = np.floor(x), np.floor(y)
            fx, fy = (x - x0)[:, None], (y - y0)[:, None]
            x0, y0 = x0.astype(np.int64), y0.astype(np.int64)
            xa, xb = wrap_index(x0, w, wrap[0]), wrap_index(x0 + 1, w, wrap[0])
            ya, yb = wrap_index(y0, h, wrap[1]), wrap_index(y0 + 1, h, wrap[1])
            top = img[ya, xa] * (1 - fx) + img[ya, xb] * fx
            bottom = img[yb, xa] * (1 - fx) + img[yb, xb] * fx
            out[sel] = top * (1 - fy) + bottom * fy
        return out


def base_albedo(scene, faces: np.ndarray, bary: np.ndarray) -> np.ndarray:
    """baseColorFactor x COLOR_0 at surface points: faces (n,) int, bary (n, 3) -> (n, 3) float32."""
    faces = np.asarray(faces, dtype=np.int64)
    colour = np.einsum("nc,ncd->nd", np.asarray(bary, dtype=np.float64),
                       scene.colour[scene.faces[faces]][..., :3].astype(np.float64))
    factor = np.asarray([m.base_color[:3] for m in scene.materials], dtype=np.float64)
    return (factor[scene.face_material[faces]] * colour).astype(np.float32)


def texture_rgb(scene, ref, chain: MipChain, faces: np.ndarray, bary: np.ndarray,
                footprint_texels: np.ndarray | None = None) -> np.ndarray:
    """The texture ``ref`` (linear RGB) at surface points on faces that use it, (n, 3).

    ``footprint_texels`` (F,) optional: per face, how many texels of the image one sample stands
    for along each axis (the mip level is its log2; texture_footprint)."""
    uv_set = scene.uv1 if ref.texcoord == 1 else scene.uv0
    uv = ref.apply(np.einsum("nc,ncd->nd", np.asarray(bary, dtype=np.float64),
                             uv_set[scene.faces[faces]].astype(np.float64)))
    lod = None if footprint_texels is None else np.log2(np.maximum(footprint_texels[faces], 1.0))
    return chain.sample(uv, ref.wrap, lod, nearest=ref.nearest)


def _texture_of(material, which: str):
    return material.base_color_texture if which == "base" else material.emissive_texture


def _texel_mean(scene, point_face: np.ndarray, point_bary: np.ndarray, factors: list, which: str,
                footprint_texels, clip: bool, dtype=np.float32) -> np.ndarray:
    """The mean over M sample points per texel of factors[j] (n, 3) x the material's ``which``
    texture ("base" or "emissive"). Images are decoded one at a time (MipChain), each point looked
    up through its material once."""
    m = point_face.shape[0]
    values = factors
    by_image: dict[int, list[int]] = {}
    for index, material in enumerate(scene.materials):
        ref = _texture_of(material, which)
        if ref is not None:
            by_image.setdefault(ref.image, []).append(index)
    if by_image:
        # per sample set: its points grouped by material (one sort), to pick each material's points
        groups = []
        for j in range(m):
            material = scene.face_material[point_face[j]]
            order = np.argsort(material, kind="stable")
            bounds = np.searchsorted(material[order], np.arange(len(scene.materials) + 1))
            groups.append((order, bounds))
        for image, materials in by_image.items():
            chain = MipChain(scene.images[image].pixels)
            for j, (order, bounds) in enumerate(groups):
                for index in materials:
                    sel = order[bounds[index]:bounds[index + 1]]
                    if len(sel):
                        ref = _texture_of(scene.materials[index], which)
                        values[j][sel] *= texture_rgb(scene, ref, chain, point_face[j][sel], point_bary[j][sel],
                                                      footprint_texels)
            del chain
    total = np.zeros_like(values[0], dtype=np.float64)
    for v in values:
        total += np.clip(v, 0.0, 1.0) if clip else v
    return (total / m).astype(dtype)


def texel_albedo(scene, point_face: np.ndarray, point_bary: np.ndarray, footprint_texels=None) -> np.ndarray:
    """The mean over M sample points per texel of baseColorFactor x COLOR_0 x baseColorTexture.

    point_face (M, T) int, point_bary (M, T, 3) -> (T, 3) float32 linear albedo, each point's
    clipped to [0, 1]."""
    m = point_face.shape[0]
    factors = [base_albedo(scene, point_face[j], point_bary[j]) for j in range(m)]
    return _texel_mean(scene, point_face, point_bary, factors, "base", footprint_texels, clip=True)


def emissive_factors(scene, scale: float = 1.0) -> np.ndarray:
    """(materials, 3) float64: each material's emissiveFactor x KHR_materials_emissive_strength x ``scale``."""
    e = np.asarray([m.emissive for m in scene.materials], dtype=np.float64).reshape(-1, 3)
    return e * float(scale)


def texel_emission(scene, point_face: np.ndarray, point_bary: np.ndarray, footprint_texels=None,
                   scale: float = 1.0) -> np.ndarray:
    """The mean over M sample points per texel of emissiveFactor (x strength x ``scale``) x
    emissiveTexture, (T, 3) float64 linear exitance (not clipped: an emitter may exceed 1)."""
    m = point_face.shape[0]
    factor = emissive_factors(scene, scale)
    factors = [factor[scene.face_material[point_face[j]]] for j in range(m)]
    return _texel_mean(scene, point_face, point_bary, factors, "emissive", footprint_texels, clip=False,
                       dtype=np.float64)


def texture_footprint(scene, lightmap_uv: np.ndarray, resolution: int, samples_per_texel: int,
                      which: str = "base") -> np.ndarray:
    """Per face: image texels of its material's ``which`` texture ("base" or "emissive") per bake
    sample along each axis, (F,) float64.

    A lightmap texel of a face covers area(texture UVs) / area(lightmap UVs) of its image's texels;
    ``samples_per_texel`` points share it, so each stands for that divided by the sample count.
    Faces without that texture get 1.
    """
    out = np.ones(len(scene.faces))

    def area2(t):  # (F, 3, 2) -> (F,) |twice the signed area|
        return np.abs((t[:, 1, 0] - t[:, 0, 0]) * (t[:, 2, 1] - t[:, 0, 1])
                      - (t[:, 1, 1] - t[:, 0, 1]) * (t[:, 2, 0] - t[:, 0, 0]))

    lm = area2(lightmap_uv.astype(np.float64) * resolution)
    for index, m in enumerate(scene.materials):
        ref = _texture_of(m, which)
        if ref is None:
            continue
        sel = np.flatnonzero(scene.face_material == index)
        h, w = scene.images[ref.image].pixels.shape[:2]
        uv_set = scene.uv1 if ref.texcoord == 1 else scene.uv0
        uv = ref.apply(uv_set[scene.faces[sel]].reshape(-1, 2)).reshape(-1, 3, 2) * (w, h)
        ratio = area2(uv) / np.maximum(lm[sel], 1e-12) / max(samples_per_texel, 1)
        out[sel] = np.sqrt(np.maximum(ratio, 1.0))
    return out
