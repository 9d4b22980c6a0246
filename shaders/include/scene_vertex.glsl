// Vertex stage shared by every scene program (viewer/render/gl.py SceneMesh layout).
uniform mat4 u_view_proj;

in vec3 in_position;
in vec3 in_normal;
in vec2 in_lightmap_uv;
in vec3 in_albedo;   // linear: baseColorFactor x COLOR_0
in vec2 in_base_uv;  // the base-colour texture's UV (its set and KHR_texture_transform applied)

out vec3 v_position;
out vec3 v_normal;
out vec2 v_uv;
out vec3 v_albedo;
out vec2 v_base_uv;

void main() {
    v_position = in_position;
    v_normal = in_normal;
    v_uv = in_lightmap_uv;
    v_albedo = in_albedo;
    v_base_uv = in_base_uv;
    gl_Position = u_view_proj * vec4(in_position, 1.0);
}
