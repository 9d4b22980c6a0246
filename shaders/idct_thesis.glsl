#version 330
// `gpu-idct/thesis`: the thesis's runtime IDCT (section 4.6), per fragment: K cosines and, with
// the blur, K x 25 texture fetches. Kept as the thesis did it, with its slips fixed (ERRATA 4):
// the DCT-III basis of include/dct.glsl, and the 5x5 box loop its listing left out.
#if defined VERTEX_SHADER
#include "scene_vertex.glsl"
#elif defined FRAGMENT_SHADER
#include "scene_fragment.glsl"
#include "sigmoid.glsl"
#include "dct.glsl"

uniform sampler2DArray u_coeffs;
uniform float u_index;              // fractional sample index: phase * NUM_SAMPLES, below NUM_SAMPLES
// dequantization per layer (.rgb): coefficient = fetch * scale + offset; uniform blocks, not
// default-block arrays, which overflow the uniform components once K nears N
layout(std140) uniform Scale { vec4 u_scale[NUM_COEFFS]; };
layout(std140) uniform Offset { vec4 u_offset[NUM_COEFFS]; };
uniform float u_center;             // added back after the IDCT (128)
uniform bool u_sigmoid;
uniform float u_sigmoid_a;

void main() {
    vec2 texel = 1.0 / vec2(textureSize(u_coeffs, 0).xy);
    vec3 sum = vec3(0.0);
    for (int k = 0; k < NUM_COEFFS; ++k) {
        float w = dct_weight(u_index, k, NUM_SAMPLES);
#if BLUR5
        vec3 fetch = vec3(0.0);
        for (int i = -BLUR_RADIUS; i <= BLUR_RADIUS; ++i)
            for (int j = -BLUR_RADIUS; j <= BLUR_RADIUS; ++j)
                fetch += texture(u_coeffs, vec3(v_uv + vec2(i, j) * texel, float(k))).rgb;
        fetch /= float((2 * BLUR_RADIUS + 1) * (2 * BLUR_RADIUS + 1));
#else
        vec3 fetch = texture(u_coeffs, vec3(v_uv, float(k))).rgb;
#endif
        sum += w * (fetch * u_scale[k].rgb + u_offset[k].rgb);
    }
    vec3 value = clamp((sum + u_center) / 255.0, 0.0, 1.0);
    if (u_sigmoid) value = contrast_curve(value, u_sigmoid_a);
    f_colour = shade_encoded(surface_albedo(), value);
}
#endif
