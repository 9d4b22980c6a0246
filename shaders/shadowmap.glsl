#version 330
// `shadowmap`, pass 2: the real-time baseline. Direct sun with a shadow-map test plus the bake's own
// sky term, so it differs from the baked modes only in how the sun's visibility is found. Same lighting
// model as viewer/bake/raytrace.py.
//
// The filter is the (2 PCF_RADIUS + 1)^2 taps of hardware 2x2 comparisons, one texel apart, written
// out as what they add up to: every texel of a (2 PCF_RADIUS + 2)^2 block, weighted (1 - f), 1, ...,
// 1, f per axis. Each texel is compared against the receiver's own plane *at that texel's centre*
// (receiver-plane depth), not against the depth of the fragment itself: a plane tilted to the sun
// then never shadows itself however wide the kernel, with no bias that grows with the kernel, so light
// does not leak at contacts or under thin objects. What remains is a slope-scaled epsilon of a fraction
// of a texel (the depth map's rasterization and the derivatives' rounding).
// The block is read with textureGather where the driver has it (GL_ARB_texture_gather: 2x2 texels a
// fetch, 9 instead of 36), else texel by texel; the sum is the same (NO_SHADOW_GATHER forces the latter).
#extension GL_ARB_texture_gather : enable
#if defined GL_ARB_texture_gather && !defined NO_SHADOW_GATHER
#define SHADOW_GATHER 1
#endif
#if defined VERTEX_SHADER
#include "scene_vertex.glsl"
#elif defined FRAGMENT_SHADER
#include "scene_fragment.glsl"

uniform sampler2D u_shadow_map;    // depth from the sun in [0, 1], fetched per texel (no comparison)
uniform sampler2D u_sky_visibility;
uniform mat4 u_light_view_proj;
uniform mat3 u_normal_to_map;      // inverse transpose of d(map uv, depth) / d(world): normals to the map
uniform vec3 u_toward_sun;
uniform vec3 u_sun_rgb;
uniform vec3 u_sky_rgb;            // already times sky_scale(phase)
uniform float u_texel_depth;       // [0, 1] depth units across one texel's width (the map's texel / its depth range)
uniform float u_epsilon;           // texels: the constant part of the epsilon, as a depth of that many texel widths
uniform float u_slope_epsilon;     // texels: the slope-scaled part, as a lateral error of that many texels

// the steepest receiver plane followed, as the tangent of its angle to the sun's rays: steeper ones
// (max(N . s, 0) < 0.02) are taken as this steep
const float MAX_TAN = 50.0;

float sun_visibility(vec3 s, vec3 plane) {
    // plane: the receiver's normal in (map uv, depth) space; its depth over the map is
    // s.z + g . (uv - s.xy) with g = -plane.xy / plane.z
    ivec2 size = textureSize(u_shadow_map, 0);
    vec2 st = s.xy * vec2(size) - 0.5;  // in texels, texel k's centre at k
    vec2 base = floor(st);
    vec2 f = st - base;
    float nz = abs(plane.z) > 1e-20 ? plane.z : 1e-20;
    vec2 g = -plane.xy / nz / vec2(size);  // depth per texel along x and y
    float tan_theta = length(g) / u_texel_depth;
    if (tan_theta > MAX_TAN) {
        g *= MAX_TAN / tan_theta;
        tan_theta = MAX_TAN;
    }
    float ref0 = s.z - u_texel_depth * (u_epsilon + u_slope_epsilon * tan_theta);
    float lit = 0.0;
#if SHADOW_GATHER
    // texels (i, j) and (i + 1, j + 1) of the block, 2 x 2 at a time: the gather at their shared corner
    // returns (i, j + 1), (i + 1, j + 1), (i + 1, j), (i, j) in x, y, z, w
    for (int j = -PCF_RADIUS; j <= PCF_RADIUS + 1; j += 2) {
        vec2 wy = vec2(j == -PCF_RADIUS ? 1.0 - f.y : 1.0, j + 1 == PCF_RADIUS + 1 ? f.y : 1.0);
        for (int i = -PCF_RADIUS; i <= PCF_RADIUS + 1; i += 2) {
            vec2 wx = vec2(i == -PCF_RADIUS ? 1.0 - f.x : 1.0, i + 1 == PCF_RADIUS + 1 ? f.x : 1.0);
            vec2 t = base + vec2(i, j);
            vec4 depth = textureGather(u_shadow_map, (t + 1.0) / vec2(size));
            float ref = ref0 + dot(g, t - st);
            vec4 refs = ref + vec4(g.y, g.x + g.y, g.x, 0.0);
            vec4 weight = vec4(wx.x * wy.y, wx.y * wy.y, wx.y * wy.x, wx.x * wy.x);
            lit += dot(weight, vec4(lessThanEqual(refs, depth)));
        }
    }
#else
    for (int j = -PCF_RADIUS; j <= PCF_RADIUS + 1; ++j) {
        float wy = j == -PCF_RADIUS ? 1.0 - f.y : (j == PCF_RADIUS + 1 ? f.y : 1.0);
        for (int i = -PCF_RADIUS; i <= PCF_RADIUS + 1; ++i) {
            float wx = i == -PCF_RADIUS ? 1.0 - f.x : (i == PCF_RADIUS + 1 ? f.x : 1.0);
            vec2 t = base + vec2(i, j);  // the texel, and its centre in the units of st
            ivec2 texel = clamp(ivec2(t), ivec2(0), size - 1);
            float ref = ref0 + dot(g, t - st);  // the receiver's plane at the texel's centre
            lit += wx * wy * float(ref <= texelFetch(u_shadow_map, texel, 0).r);
        }
    }
#endif
    return lit / float((2 * PCF_RADIUS + 1) * (2 * PCF_RADIUS + 1));
}

void main() {
    vec3 n = normalize(v_normal);
    // the receiver's plane from the triangle itself (flat, whatever the shading normals), in uniform
    // control flow for the derivatives
    vec3 geometric = cross(dFdx(v_position), dFdy(v_position));
    if (dot(geometric, geometric) < 1e-30) geometric = n;
    float ndotl = max(dot(n, u_toward_sun), 0.0);
    float visible = 0.0;
    if (ndotl > 0.0) {
        vec4 p = u_light_view_proj * vec4(v_position, 1.0);
        visible = sun_visibility(p.xyz / p.w * 0.5 + 0.5, u_normal_to_map * geometric);
    }
    vec3 light = u_sun_rgb * ndotl * visible + u_sky_rgb * texture(u_sky_visibility, v_uv).r;
    f_colour = shade_linear(surface_albedo(), light);
}
#endif
