"""The per-tile weights of the principal-component expansions (`pca`'s square tiles, and `sunvis`'s
bounce light, per cluster of charts; shaders/include/pca_tiles.glsl): per tile or cluster, K weights
and a bias, rewritten on the CPU per keyframe.

Per tile, TILE_STRIDE = ceil((K + 1) / 4) vec4: in a std140 uniform block where it fits
GL_MAX_UNIFORM_BLOCK_SIZE, else in a TILE_STRIDE x tiles^2 RGBA32F texture, read a vec4 at a time.
Measured on llvmpipe (thesis-room, 1024^2, K = 4, 32 x 32 tiles, alternating runs): a full keyframe
expansion took 21-24 ms from the block against 31-34 ms from an R32F texture read one weight at a
time. The block does not fit sunvis's clusters at their default of at most 64 x 64 (up to 128 KiB;
llvmpipe allows 64) nor `pca`'s K = 16 (80 KiB).
"""

from __future__ import annotations

import numpy as np

from viewer.render.gl import STD140_VEC4, gl_limit, set_uniform

def tile_table(tables: dict, phase: float, samples: int, scale: float = 1.0) -> np.ndarray:
    """(T, K + 1) float32 (T tiles or clusters) C-contiguous at ``phase``: each tile's K weights (of the codes,
    times ``scale``) and its bias (viewer/codec/pca.py weights); tables: basis, mean, offset, step."""
    from viewer.codec import pca

    weight, bias = pca.weights(tables, phase * samples)
    return np.ascontiguousarray(np.concatenate([weight * np.float32(scale), bias[:, None]], axis=1), np.float32)


BLOCK_BINDING = 3  # uniform-block binding point of TileWeights (gpu-idct's blocks use 0..2)


class TileWeights:
    """The weights of one encoding's tables (``basis``, ``mean``, ``offset``, ``step``: viewer/codec/pca.py)
    for N samples, written for one phase at a time (``at``). One row per table row: tiles^2 square
    tiles (``tiles`` given, and checked against the tables) or any number of clusters (None)."""

    def __init__(self, ctx, layers: int, tiles: int | None, tables: dict, samples: int):
        self.tables = {key: np.asarray(tables[key], np.float32) for key in ("basis", "mean", "offset", "step")}
        self.ctx, self.k, self.count = ctx, int(layers), int(self.tables["basis"].shape[0])
        if tiles is not None and int(tiles) ** 2 != self.count:
            raise ValueError(f"{self.count} table rows for {tiles} x {tiles} tiles")
        self.samples = int(samples)
        self.phase = None  # of the weights written last
        self.stride = -(-(self.k + 1) // 4)  # vec4 per tile
        self.block = self.count * self.stride * STD140_VEC4 <= gl_limit(ctx, "GL_MAX_UNIFORM_BLOCK_SIZE", 16384)
        if self.block:
            self.buffer = ctx.buffer(reserve=self.count * self.stride * STD140_VEC4)
        else:
            self.texture = ctx.texture((self.stride, self.count), 4, dtype="f4")
            self.texture.filter = (ctx.NEAREST, ctx.NEAREST)

    @property
    def defines(self) -> dict:
        """The program defines that select the layout in pca_tiles.glsl."""
        return {"TILE_STRIDE": self.stride, "TILE_COUNT": self.count, **({"TILE_BLOCK": 1} if self.block else {})}

    @property
    def nbytes(self) -> int:
        return self.count * self.stride * STD140_VEC4

    @property
    def label(self) -> str:
        return "tile weights (uniform block)" if self.block else "tile weights (RGBA32F)"

    def table(self, phase: float) -> np.ndarray:
        """(tiles^2, K + 1) float32 at ``phase``: each tile's weights (times 255: the layers are read as
        bytes / 255) and its bias."""
        return tile_table(self.tables, phase, self.samples, 255.0)

    def at(self, phase: float) -> None:
        """The weights of ``phase`` on the GPU (written only when the phase changed)."""
        if self.phase != phase:
            self.write(self.table(phase))
            self.phase = phase

    def write(self, table: np.ndarray) -> None:
        """(tiles^2, K + 1) float32: each tile's weights and its bias."""
        table = np.asarray(table, np.float32).reshape(self.count, self.k + 1)
        padded = np.zeros((self.count, self.stride * 4), np.float32)
        padded[:, :self.k + 1] = table
        (self.buffer if self.block else self.texture).write(padded)

    def bind(self, prog, unit: int) -> None:
        """Bind for ``prog``: the block to BLOCK_BINDING, or the texture to texture ``unit``."""
        if self.block:
            self.buffer.bind_to_uniform_block(BLOCK_BINDING)
            prog["TileWeights"].binding = BLOCK_BINDING
        else:
            self.texture.use(unit)
            set_uniform(prog, "u_weights", unit)

    def release(self) -> None:
        (self.buffer if self.block else self.texture).release()
