#version 330
// `sunvis`: V_sun at the frame's phase into the alpha of the keyframe the scene pass reads first
// (u_smooth0), so that one fetch gives both: the texels' 8-bit codes round(V x levels), uploaded
// from the CPU (viewer/render/visibility.py) into an R8 texture, copied code for code (the colour
// mask keeps the keyframe's RGB; a band of rows by scissor where only those changed).
#if defined VERTEX_SHADER
#include "fullscreen_vertex.glsl"
#elif defined FRAGMENT_SHADER
in vec2 v_screen_uv;
out vec4 f_value;

uniform sampler2D u_codes;  // (W, H) R8: V codes / 255

void main() {
    f_value = vec4(0.0, 0.0, 0.0, texelFetch(u_codes, ivec2(gl_FragCoord.xy), 0).r);
}
#endif
