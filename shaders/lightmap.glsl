#version 330
// The light from rebuilt lightmaps (values / 255): `cpu-idct` (rebuilt on the CPU and uploaded)
// and `gpu-idct/fast` (expanded on the GPU). Two keyframes around the frame's phase are mixed
// (viewer/render/keyframes.py); the sigmoid of eq. 4.2 is applied per fragment after the
// bilinear filter and the mix, in the order of the per-fragment IDCT. The keyframes are RGBA8
// and already clipped to [0, 1], so the mix needs no clamp. SIGMOID (0/1) is a define, not a
// uniform branch: one program each (the branch cost 0.7 ms a frame at 1920x1080 on llvmpipe).
#if defined VERTEX_SHADER
#include "scene_vertex.glsl"
#elif defined FRAGMENT_SHADER
#include "scene_fragment.glsl"
#include "sigmoid.glsl"

uniform sampler2D u_lightmap0;  // keyframe before the phase
uniform sampler2D u_lightmap1;  // keyframe after it
uniform float u_mix;
uniform float u_sigmoid_a;

void main() {
    vec3 value = mix(texture(u_lightmap0, v_uv).rgb, texture(u_lightmap1, v_uv).rgb, u_mix);
#if SIGMOID
    value = contrast_curve(value, u_sigmoid_a);
#endif
    f_colour = shade_encoded(surface_albedo(), value);
}
#endif
