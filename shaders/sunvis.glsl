#version 330
// Mode `sunvis`, the scene pass: the smooth part of the light (sky and bounce light) mixed from the
// two keyframes around the phase (sunvis_smooth.glsl), V_sun at the frame's exact phase from the
// first keyframe's alpha (viewer/render/visibility.py updates the texels whose ramps move,
// sunvis_visibility.glsl copies them in), and the direct sun from the fragment's normal
// (sunvis_light.glsl). No blur, no sigmoid.
#if defined VERTEX_SHADER
#include "scene_vertex.glsl"
#elif defined FRAGMENT_SHADER
#include "scene_fragment.glsl"
#include "sunvis_light.glsl"

uniform sampler2D u_smooth0;  // keyframe before the phase (the smooth part's root), V_sun at the phase in alpha
uniform sampler2D u_smooth1;  // keyframe after it
uniform float u_mix;
uniform float u_vis_scale;    // V = alpha x this (255 / levels)

void main() {
    vec4 first = texture(u_smooth0, v_uv);
    vec3 root = mix(first.rgb, texture(u_smooth1, v_uv).rgb, u_mix);
    vec3 light = sunvis_light(root, first.a * u_vis_scale, normalize(v_normal));
    f_colour = shade_linear(surface_albedo(), light);
}
#endif
