#version 330
// Modes `lerp` and `nearest`: the baked samples as a texture array, the two samples around
// the phase mixed linearly (thesis section 4.3, eq. 4.1). The thesis's listing read sample1
// twice, one of them with a LOD bias of -2 (ERRATA 3); this reads both samples plainly.
#if defined VERTEX_SHADER
#include "scene_vertex.glsl"
#elif defined FRAGMENT_SHADER
#include "scene_fragment.glsl"

uniform sampler2DArray u_samples;
uniform int u_layer0;  // sample before the phase
uniform int u_layer1;  // sample after it (wraps to 0 after the last, as the thesis did)
uniform float u_mix;   // 0 at u_layer0, 1 at u_layer1 (eq. 4.1's timeZone); 0 for `nearest`

void main() {
    vec3 a = texture(u_samples, vec3(v_uv, float(u_layer0))).rgb;
    vec3 b = texture(u_samples, vec3(v_uv, float(u_layer1))).rgb;
    f_colour = shade_encoded(surface_albedo(), mix(a, b, u_mix));
}
#endif
