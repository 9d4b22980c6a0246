// DCT-III weight of coefficient k at fractional sample index x of n samples.
// Mirrors viewer/codec/dct.py weights(); tests/render/test_glsl.py checks they agree.
// The thesis's listing (section 4.6) used cos(2 (index + 1) k pi / (2 N)) and pi = 3.1415:
// a half-sample shift (ERRATA 4). This is the DCT-III.
const float DCT_PI = 3.14159265358979323846;

float dct_weight(float x, int k, int n) {
    float c = (k == 0) ? sqrt(1.0 / float(n)) : sqrt(2.0 / float(n));
    return c * cos(DCT_PI * (x + 0.5) * float(k) / float(n));
}
