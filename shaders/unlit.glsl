#version 330
// The benchmark's geometry reference: the scene mesh with the albedo alone (no
// light): what drawing the polygons costs, whatever lights them (viewer/bench.py).
#if defined VERTEX_SHADER
#include "scene_vertex.glsl"
#elif defined FRAGMENT_SHADER
#include "scene_fragment.glsl"

void main() {
    f_colour = vec4(surface_albedo(), 1.0);
}
#endif
