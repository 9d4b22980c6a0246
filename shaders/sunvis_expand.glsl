#version 330
// `sunvis`: the light at the frame's exact phase, one lightmap texel per fragment, every frame
// (viewer/codec/codecs/sunvis.py is the Python reference; tests/test_sunvis_codec.py compares them):
//   sun  = SUN_RGB max(N . s(p), 0) V_sun(p), V_sun from the texel's visibility ramps,
//   sky  = sky_strength SKY_RGB sky_scale(p) V_sky (the scalar factor comes as u_sky_rgb),
//   rest = the bounce light, K per-tile principal-component layers (weights per tile in u_weights),
// summed in linear light and written as sRGB codes (RGBA8), as the baked samples are stored.
#if defined VERTEX_SHADER
#include "fullscreen_vertex.glsl"
#elif defined FRAGMENT_SHADER
#include "srgb.glsl"
#include "pca_tiles.glsl"
in vec2 v_screen_uv;
out vec4 f_value;

uniform sampler2DArray u_rest;   // (W, H, K) RGB8: the rest's codes / 255
uniform sampler2D u_weights;     // (K + 1, tiles^2) R32F: weight x 255 per layer, the bias last
uniform sampler2D u_normal;      // (W, H) RGB32F texel normals (0 where uncovered)
uniform sampler2D u_sky;         // (W, H) R32F V_sky
uniform sampler2D u_v0;          // (W, H) R32F visible points at p = 0
uniform isampler2D u_range;      // (W, H) RG32I: first ramp, ramp count
uniform sampler2D u_ramps;       // (RAMP_WIDTH, rows) RGBA32F: start, end, delta (points), 0
uniform int u_tiles;
uniform ivec2 u_size;
uniform vec3 u_rest_lo;          // linear light of rest code 0
uniform vec3 u_rest_step;        // linear light per rest code
uniform vec3 u_sun_dir;          // toward the sun at the phase
uniform vec3 u_sun_rgb;
uniform vec3 u_sky_rgb;          // sky_strength x SKY_RGB x sky_scale(phase)
uniform float u_phase;
uniform float u_points;          // M, the jittered points per texel

void main() {
    ivec2 texel = ivec2(gl_FragCoord.xy);
    vec3 rest = pca_tile_codes(u_rest, u_weights, texel, u_tiles, u_size);
    float v = texelFetch(u_v0, texel, 0).r;
    ivec2 range = texelFetch(u_range, texel, 0).xy;
    for (int i = 0; i < range.y; ++i) {
        int index = range.x + i;
        vec4 ramp = texelFetch(u_ramps, ivec2(index % RAMP_WIDTH, index / RAMP_WIDTH), 0);
        float done = u_phase >= ramp.y ? 1.0 : (u_phase <= ramp.x ? 0.0 : (u_phase - ramp.x) / (ramp.y - ramp.x));
        v += ramp.z * done;
    }
    v = clamp(v / u_points, 0.0, 1.0);
    float ndotl = max(dot(texelFetch(u_normal, texel, 0).xyz, u_sun_dir), 0.0);
    vec3 light = u_sun_rgb * (ndotl * v) + u_sky_rgb * texelFetch(u_sky, texel, 0).r
               + u_rest_lo + rest * u_rest_step;
    f_value = vec4(srgb_oetf(clamp(light, 0.0, 1.0)), 1.0);  // RGBA8: rounded to 1/255 on write
}
#endif
