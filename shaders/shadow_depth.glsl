#version 330
// `shadowmap`, pass 1: depth from the sun (orthographic, fitted to the scene's bounds).
#if defined VERTEX_SHADER
uniform mat4 u_light_view_proj;
in vec3 in_position;
void main() {
    gl_Position = u_light_view_proj * vec4(in_position, 1.0);
}
#elif defined FRAGMENT_SHADER
void main() {}
#endif
