#version 330
// `pca`: expand the K per-tile principal-component layers into a lightmap-sized keyframe texture
// (viewer/codec/pca.py). Each atlas tile has its own basis, so the weights of the keyframe's phase
// are per tile (weight of layer k, times 255 as the layers are read as normalized bytes, then the
// tile's bias), written on the CPU per keyframe into a uniform block or a float texture
// (pca_tiles.glsl). K fetches of the layers per texel; the keyframe is RGBA8 (light / 255),
// mixed on screen like `gpu-idct/fast`'s (lightmap.glsl).
#if defined VERTEX_SHADER
#include "fullscreen_vertex.glsl"
#elif defined FRAGMENT_SHADER
#include "pca_tiles.glsl"
in vec2 v_screen_uv;
out vec4 f_value;

uniform sampler2DArray u_coeffs;  // (W, H, K) RGB8: the stored codes / 255
uniform int u_tiles;              // tiles per side
uniform ivec2 u_size;             // the atlas, texels

void main() {
    vec3 sum = pca_tile_codes(u_coeffs, ivec2(gl_FragCoord.xy), u_tiles, u_size);
    f_value = vec4(clamp(sum * (1.0 / 255.0), 0.0, 1.0), 1.0);  // RGBA8: rounded to 1/255 on write
}
#endif
