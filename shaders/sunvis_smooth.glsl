#version 330
// `sunvis`: one keyframe of the light's smooth part at a keyframe phase, one lightmap texel per
// fragment (a band of rows per frame, viewer/render/keyframes.py):
//   sky  = sky_strength SKY_RGB sky_scale(p) V_sky (the scalar factor comes as u_sky_rgb),
//   rest = the bounce light, K principal-component layers with the weights of the texel's cluster
//          (u_cluster; the table's layout: pca_tiles.glsl),
// summed in linear light and written as its square root (RGBA8, sunvis_light.glsl says why). The
// direct sun is not in it: the scene pass (sunvis.glsl) adds it per fragment at the exact phase.
#if defined VERTEX_SHADER
#include "fullscreen_vertex.glsl"
#elif defined FRAGMENT_SHADER
#include "pca_tiles.glsl"
in vec2 v_screen_uv;
out vec4 f_value;

uniform sampler2DArray u_rest;   // (W, H, K) RGB8: the rest's codes / 255
uniform sampler2D u_sky;         // (W, H) R16 V_sky
uniform usampler2D u_cluster;    // (W, H) R16UI: each texel's cluster (a row of the weights' table)
uniform vec3 u_rest_lo;          // linear light of rest code 0
uniform vec3 u_rest_step;        // linear light per rest code
uniform vec3 u_sky_rgb;          // sky_strength x SKY_RGB x sky_scale(phase)

void main() {
    ivec2 texel = ivec2(gl_FragCoord.xy);
    vec3 rest = pca_cluster_codes(u_rest, texel, int(texelFetch(u_cluster, texel, 0).r));
    vec3 light = u_sky_rgb * texelFetch(u_sky, texel, 0).r + u_rest_lo + rest * u_rest_step;
    f_value = vec4(sqrt(clamp(light, 0.0, 1.0)), 1.0);  // RGBA8: rounded to 1/255 on write
}
#endif
