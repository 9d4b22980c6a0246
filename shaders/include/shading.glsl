// Final shading shared by every mode: albedo x light, so modes differ only in the light.
// Light arrives either sRGB-encoded in [0, 1] (baked values / 255) or linear.
#include "srgb.glsl"

uniform bool u_light_only;  // debug view: the light alone, albedo = 1
uniform float u_exposure;   // linear multiplier, 1.0 by default (viewer/constants.py)

vec4 shade_linear(vec3 albedo, vec3 light) {
    vec3 colour = u_light_only ? light : albedo * light;
    return vec4(srgb_oetf(colour * u_exposure), 1.0);
}

vec4 shade_encoded(vec3 albedo, vec3 encoded_light) {
    return shade_linear(albedo, srgb_eotf(clamp(encoded_light, 0.0, 1.0)));
}
