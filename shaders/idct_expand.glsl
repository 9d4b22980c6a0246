#version 330
// `gpu-idct/fast`, pass 1: expand the K coefficient layers into a lightmap-sized texture.
// The K DCT weights of the frame's phase, times each layer's dequantization scale, arrive as
// one vec3 per layer (computed once per frame on the CPU by viewer.codec.weights) in a uniform
// block (a default-block uniform array would overflow the uniform components once K nears N), so
// each texel costs K fetches and K multiply-adds: no cosines, no per-fragment work on screen.
// The 5x5 blur, when on, is already in the (prefiltered) layers. The keyframe is RGBA8 (light / 255,
// clipped), the sigmoid runs later per fragment (lightmap.glsl).
#if defined VERTEX_SHADER
#include "fullscreen_vertex.glsl"
#elif defined FRAGMENT_SHADER
in vec2 v_screen_uv;
out vec4 f_value;

uniform sampler2DArray u_coeffs;
layout(std140) uniform Weights {
    vec4 u_weight[NUM_COEFFS];       // .rgb: w_k(phase) * dequantization scale of layer k
};
uniform vec3 u_bias;                // sum_k w_k * dequantization offset_k + center

void main() {
    ivec2 texel = ivec2(gl_FragCoord.xy);
    vec3 sum = u_bias;
    for (int k = 0; k < NUM_COEFFS; ++k) {
        sum += u_weight[k].rgb * texelFetch(u_coeffs, ivec3(texel, k), 0).rgb;
    }
    f_value = vec4(clamp(sum * (1.0 / 255.0), 0.0, 1.0), 1.0);  // RGBA8: rounded to 1/255 on write
}
#endif
