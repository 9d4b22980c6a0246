#version 330
// `shadowmap`, pass 2: the real-time baseline. Direct sun with a shadow-map test (constant
// depth bias of section 4.7.2, PCF over a (2 PCF_RADIUS + 1)^2 kernel of hardware 2x2
// comparisons) plus the bake's own sky term, so it differs from the baked modes only in how the
// sun's visibility is found. Same lighting model as viewer/bake/raytrace.py.
#if defined VERTEX_SHADER
#include "scene_vertex.glsl"
#elif defined FRAGMENT_SHADER
#include "scene_fragment.glsl"

uniform sampler2DShadow u_shadow_map;
uniform sampler2D u_sky_visibility;
uniform mat4 u_light_view_proj;
uniform vec3 u_toward_sun;
uniform vec3 u_sun_rgb;
uniform vec3 u_sky_rgb;       // already times sky_scale(phase)
uniform float u_depth_bias;   // in [0, 1] depth units (the thesis: 0.005)

void main() {
    vec3 n = normalize(v_normal);
    float ndotl = max(dot(n, u_toward_sun), 0.0);
    float visible = 0.0;
    if (ndotl > 0.0) {
        vec4 p = u_light_view_proj * vec4(v_position, 1.0);
        vec3 s = p.xyz / p.w * 0.5 + 0.5;
        vec2 texel = 1.0 / vec2(textureSize(u_shadow_map, 0));
        for (int i = -PCF_RADIUS; i <= PCF_RADIUS; ++i)
            for (int j = -PCF_RADIUS; j <= PCF_RADIUS; ++j)
                visible += texture(u_shadow_map, vec3(s.xy + vec2(i, j) * texel, s.z - u_depth_bias));
        visible /= float((2 * PCF_RADIUS + 1) * (2 * PCF_RADIUS + 1));
    }
    vec3 light = u_sun_rgb * ndotl * visible + u_sky_rgb * texture(u_sky_visibility, v_uv).r;
    f_colour = shade_linear(surface_albedo(), light);
}
#endif
