// Per-tile principal components (viewer/codec/pca.py): a texel's NUM_LAYERS stored codes (an RGB8
// texture array, read as codes / 255) times its tile's weights, plus the tile's bias; the weights
// table is (NUM_LAYERS + 1) x tiles^2 R32F (weight x 255 per layer, the bias last). Shared by
// pca_expand.glsl and sunvis_smooth.glsl (its bounce light).
vec3 pca_tile_codes(sampler2DArray layers, sampler2D weights, ivec2 texel, int tiles, ivec2 size) {
    int tile = ((texel.y * tiles) / size.y) * tiles + (texel.x * tiles) / size.x;
    vec3 sum = vec3(texelFetch(weights, ivec2(NUM_LAYERS, tile), 0).r);
    for (int k = 0; k < NUM_LAYERS; ++k) {
        sum += texelFetch(weights, ivec2(k, tile), 0).r * texelFetch(layers, ivec3(texel, k), 0).rgb;
    }
    return sum;
}
