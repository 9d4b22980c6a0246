// Per-layer values (one vec3 per coefficient layer k) from a table texture of LAYER_TABLE_ROW
// texels a row (viewer/render/gl.py layer_table): texel (k % row, k / row), exact float32.
// A texture instead of a uniform array, so K may reach N whatever the GL's uniform limits.
vec3 layer_value(sampler2D table, int k) {
    return texelFetch(table, ivec2(k % LAYER_TABLE_ROW, k / LAYER_TABLE_ROW), 0).rgb;
}
