// sRGB transfer curve (IEC 61966-2-1), the encoding of the baked samples ("srgb8").
// Mirrors viewer/color.py (srgb_eotf, srgb_oetf); tests/render/test_glsl.py checks they agree.

float srgb_eotf(float v) {  // encoded [0, 1] -> linear [0, 1]
    v = clamp(v, 0.0, 1.0);
    return v <= 0.04045 ? v / 12.92 : pow((v + 0.055) / 1.055, 2.4);
}

vec3 srgb_eotf(vec3 v) {
    return vec3(srgb_eotf(v.r), srgb_eotf(v.g), srgb_eotf(v.b));
}

float srgb_oetf(float x) {  // linear [0, 1] -> encoded [0, 1]
    x = clamp(x, 0.0, 1.0);
    return x <= 0.0031308 ? 12.92 * x : 1.055 * pow(x, 1.0 / 2.4) - 0.055;
}

vec3 srgb_oetf(vec3 x) {
    return vec3(srgb_oetf(x.r), srgb_oetf(x.g), srgb_oetf(x.b));
}
