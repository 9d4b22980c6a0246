// Per-tile principal components (viewer/codec/pca.py): a texel's NUM_LAYERS stored codes (an RGB8
// texture array, read as codes / 255) times its tile's (or cluster's) weights, plus its bias. Per tile the
// table holds TILE_STRIDE vec4: the weights (x 255) then the bias, zero-padded
// (viewer/render/tile_weights.py); in a uniform block where it fits the GL's limit (TILE_BLOCK
// defined) or else in a TILE_STRIDE x tiles^2 RGBA32F texture, read a vec4 at a time.
// Shared by pca_expand.glsl and sunvis_smooth.glsl (its bounce light, per cluster of charts).
#ifdef TILE_BLOCK
layout(std140) uniform TileWeights {
    vec4 tile_table[TILE_COUNT * TILE_STRIDE];
};

vec4 tile_vec4(int tile, int j) {
    return tile_table[tile * TILE_STRIDE + j];
}
#else
uniform sampler2D u_weights;  // (TILE_STRIDE, tiles^2) RGBA32F

vec4 tile_vec4(int tile, int j) {
    return texelFetch(u_weights, ivec2(j, tile), 0);
}
#endif

// The codes of the texel's layers with the weights of row ``tile`` of the table (any clustering:
// sunvis_smooth.glsl reads each texel's cluster).
vec3 pca_cluster_codes(sampler2DArray layers, ivec2 texel, int tile) {
    vec3 sum = vec3(0.0);
    for (int j = 0; j < TILE_STRIDE; ++j) {
        vec4 w = tile_vec4(tile, j);
        for (int c = 0; c < 4; ++c) {
            int k = 4 * j + c;
            if (k < NUM_LAYERS) {
                sum += w[c] * texelFetch(layers, ivec3(texel, k), 0).rgb;
            } else if (k == NUM_LAYERS) {
                sum += vec3(w[c]);  // the bias
            }
        }
    }
    return sum;
}

// Square tiles (`pca`): row-major over tiles x tiles squares of the atlas (viewer/codec/pca.py).
vec3 pca_tile_codes(sampler2DArray layers, ivec2 texel, int tiles, ivec2 size) {
    int tile = ((texel.y * tiles) / size.y) * tiles + (texel.x * tiles) / size.x;
    return pca_cluster_codes(layers, texel, tile);
}
