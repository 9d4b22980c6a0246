#version 330
// Mode `compare`: two modes side by side (split) or their difference, amplified.
#if defined VERTEX_SHADER
#include "fullscreen_vertex.glsl"
#elif defined FRAGMENT_SHADER
in vec2 v_screen_uv;
out vec4 f_colour;
uniform sampler2D u_left;
uniform sampler2D u_right;
uniform bool u_difference;
uniform float u_split;     // screen x in [0, 1] where the split is
uniform float u_gain;      // difference amplification
uniform float u_line_px;   // width of the split line in pixels

void main() {
    vec3 a = texture(u_left, v_screen_uv).rgb;
    vec3 b = texture(u_right, v_screen_uv).rgb;
    if (u_difference) {
        f_colour = vec4(clamp(abs(a - b) * u_gain, 0.0, 1.0), 1.0);
    } else {
        float px = (v_screen_uv.x - u_split) * float(textureSize(u_left, 0).x);
        vec3 c = v_screen_uv.x < u_split ? a : b;
        f_colour = vec4(abs(px) < u_line_px ? vec3(1.0, 0.85, 0.2) : c, 1.0);
    }
}
#endif
