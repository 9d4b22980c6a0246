// Per-tile principal components (viewer/codec/pca.py): a texel's NUM_LAYERS stored codes (an RGB8
// texture array, read as codes / 255) times its tile's weights, plus the tile's bias. The weights
// (weight x 255 per layer, then the bias) come from a uniform block where it fits the GL's limit
// (TILE_STRIDE defined: TILE_STRIDE vec4 per tile; llvmpipe expands a third faster than from a
// texture) or else from a (NUM_LAYERS + 1) x tiles^2 R32F texture (viewer/render/tile_weights.py).
// Shared by pca_expand.glsl and sunvis_smooth.glsl (its bounce light).
#ifdef TILE_STRIDE
layout(std140) uniform TileWeights {
    vec4 tile_table[TILE_COUNT * TILE_STRIDE];
};

float tile_weight(int tile, int k) {
    return tile_table[tile * TILE_STRIDE + k / 4][k % 4];
}
#else
uniform sampler2D u_weights;  // (NUM_LAYERS + 1, tiles^2) R32F

float tile_weight(int tile, int k) {
    return texelFetch(u_weights, ivec2(k, tile), 0).r;
}
#endif

vec3 pca_tile_codes(sampler2DArray layers, ivec2 texel, int tiles, ivec2 size) {
    int tile = ((texel.y * tiles) / size.y) * tiles + (texel.x * tiles) / size.x;
    vec3 sum = vec3(tile_weight(tile, NUM_LAYERS));
    for (int k = 0; k < NUM_LAYERS; ++k) {
        sum += tile_weight(tile, k) * texelFetch(layers, ivec3(texel, k), 0).rgb;
    }
    return sum;
}
