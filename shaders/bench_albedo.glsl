#version 330
// `dynlight bench-scene`'s albedo-texture experiment: quads with a texture each, lit by a
// lightmap, drawn one draw per texture (sampler2D, ARRAY undefined) or in one draw from a
// texture array (ARRAY defined, the layer per vertex). Shading as the scene programs do it:
// a lightmap fetch decoded from sRGB, times the albedo, encoded to sRGB. moderngl makes no sRGB
// texture arrays, so both variants decode the albedo in the shader: only the draws differ.
#if defined VERTEX_SHADER
in vec2 in_position;  // clip space
in vec2 in_uv;
in float in_layer;
out vec2 v_uv;
out vec2 v_lightmap_uv;
flat out float v_layer;
void main() {
    v_uv = in_uv;
    v_lightmap_uv = in_position * 0.5 + 0.5;
    v_layer = in_layer;
    gl_Position = vec4(in_position, 0.0, 1.0);
}
#elif defined FRAGMENT_SHADER
#include "srgb.glsl"
in vec2 v_uv;
in vec2 v_lightmap_uv;
flat in float v_layer;
out vec4 f_colour;
uniform sampler2D u_lightmap;
#ifdef ARRAY
uniform sampler2DArray u_albedo;
#else
uniform sampler2D u_albedo;
#endif
void main() {
#ifdef ARRAY
    vec3 albedo = srgb_eotf(texture(u_albedo, vec3(v_uv, v_layer)).rgb);
#else
    vec3 albedo = srgb_eotf(texture(u_albedo, v_uv).rgb);
#endif
    vec3 light = srgb_eotf(texture(u_lightmap, v_lightmap_uv).rgb);
    f_colour = vec4(srgb_oetf(albedo * light), 1.0);
}
#endif
