// Fragment-stage inputs and output shared by every scene program (see scene_vertex.glsl).
#include "shading.glsl"

in vec3 v_position;
in vec3 v_normal;
in vec2 v_uv;
in vec3 v_albedo;
out vec4 f_colour;
