// Fragment-stage inputs and output shared by every scene program (see scene_vertex.glsl).
// ALBEDO_TEXTURE is defined for the draws of textured materials only (viewer/render/gl.py
// SceneProgram): the others skip the fetch.
#include "shading.glsl"

in vec3 v_position;
in vec3 v_normal;
in vec2 v_uv;
in vec3 v_albedo;
in vec2 v_base_uv;
out vec4 f_colour;

#ifdef ALBEDO_TEXTURE
uniform sampler2D u_albedo_map;  // sRGB texture: the fetch returns linear values
#endif

// Linear albedo of this fragment: baseColorFactor x COLOR_0 (per vertex) x baseColorTexture.
vec3 surface_albedo() {
#ifdef ALBEDO_TEXTURE
    return v_albedo * texture(u_albedo_map, v_base_uv).rgb;
#else
    return v_albedo;
#endif
}
