// Vertex stage shared by every scene program (viewer/render/gl.py SceneMesh layout).
uniform mat4 u_view_proj;

in vec3 in_position;
in vec3 in_normal;
in vec2 in_lightmap_uv;
in vec3 in_albedo;

out vec3 v_position;
out vec3 v_normal;
out vec2 v_uv;
out vec3 v_albedo;

void main() {
    v_position = in_position;
    v_normal = in_normal;
    v_uv = in_lightmap_uv;
    v_albedo = in_albedo;
    gl_Position = u_view_proj * vec4(in_position, 1.0);
}
