// The contrast curve of eq. 4.2: f(x) = x + a x (x - 1/2)(x - 1), clipped to [0, 1].
// a = a(hour) comes from viewer/codec/sigmoid.py contrast_a() as a uniform (one definition), for
// the curve the viewer shows: 'monotone' (a clamped to [-2, 4], where f is monotonic on [0, 1]
// and the clamp below does nothing) or 'thesis' (the exact a, whose dips the clamp crushes);
// tests/render/test_glsl.py checks this against viewer.codec.sigmoid.sigmoid().
float contrast_curve(float x, float a) {
    return clamp(x + a * x * (x - 0.5) * (x - 1.0), 0.0, 1.0);
}

vec3 contrast_curve(vec3 x, float a) {  // the same, on three channels at once
    return clamp(x + a * x * (x - 0.5) * (x - 1.0), 0.0, 1.0);
}
