#version 330
// The HUD: a text and graph image drawn by viewer/hud.py, blended over the frame.
// Drawn as a 4-vertex triangle strip from gl_VertexID, no buffers.
#if defined VERTEX_SHADER
uniform vec4 u_rect;  // x0, y0, x1, y1 in clip space
out vec2 v_uv;
void main() {
    vec2 corner = vec2(float(gl_VertexID & 1), float(gl_VertexID >> 1));
    v_uv = vec2(corner.x, 1.0 - corner.y);  // the image's first row is its top
    gl_Position = vec4(mix(u_rect.xy, u_rect.zw, corner), 0.0, 1.0);
}
#elif defined FRAGMENT_SHADER
in vec2 v_uv;
out vec4 f_colour;
uniform sampler2D u_image;
void main() {
    f_colour = texture(u_image, v_uv);
}
#endif
