#version 330
// `sunvis` at lightmap texels (tests and `SunvisMode.texel_lightmap`): what the scene pass
// (sunvis.glsl) computes per fragment, here at each texel's centre with the bake's texel normal,
// written as sRGB codes (RGBA8) to compare with the codec's Python reference texel for texel.
#if defined VERTEX_SHADER
#include "fullscreen_vertex.glsl"
#elif defined FRAGMENT_SHADER
#include "srgb.glsl"
#include "sunvis_light.glsl"
in vec2 v_screen_uv;
out vec4 f_value;

uniform sampler2D u_smooth0;
uniform sampler2D u_smooth1;
uniform float u_mix;
uniform float u_vis_scale;
uniform sampler2D u_normal;      // (W, H) RGB32F texel normals

void main() {
    ivec2 texel = ivec2(gl_FragCoord.xy);
    vec4 first = texelFetch(u_smooth0, texel, 0);
    vec3 root = mix(first.rgb, texelFetch(u_smooth1, texel, 0).rgb, u_mix);
    vec3 light = sunvis_light(root, first.a * u_vis_scale, texelFetch(u_normal, texel, 0).xyz);
    f_value = vec4(srgb_oetf(light), 1.0);
}
#endif
