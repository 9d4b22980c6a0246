#version 330
// One lightmap texture holding the light at the current phase (values / 255): used by
// `cpu-idct` (rebuilt on the CPU and uploaded) and `gpu-idct/fast` (expanded on the GPU).
#if defined VERTEX_SHADER
#include "scene_vertex.glsl"
#elif defined FRAGMENT_SHADER
#include "shading.glsl"
#include "sigmoid.glsl"
in vec3 v_position;
in vec3 v_normal;
in vec2 v_uv;
in vec3 v_albedo;
out vec4 f_colour;

uniform sampler2D u_lightmap;
uniform bool u_sigmoid;
uniform float u_sigmoid_a;

void main() {
    vec3 value = clamp(texture(u_lightmap, v_uv).rgb, 0.0, 1.0);
    if (u_sigmoid) value = contrast_curve(value, u_sigmoid_a);
    f_colour = shade_encoded(v_albedo, value);
}
#endif
