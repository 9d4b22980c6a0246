// `sunvis`'s light at a point (viewer/codec/codecs/sunvis.py is the Python reference): the direct
// sun, SUN_RGB max(N . s(p), 0) V_sun(p), analytic at the frame's phase, plus the smooth part
// (the sky and the bounce light) from the keyframes, summed in linear light and clamped to
// [0, 1] as the reference clamps before it encodes. The keyframes hold the smooth part's square
// root (sunvis_smooth.glsl): 8 bits in a gamma-2 curve keep as fine steps as sRGB codes (finer
// near black) and decode with a product, where the sRGB curve's pow cost llvmpipe about 6 ms a
// frame at 1920x1080.

uniform vec3 u_sun_dir;  // toward the sun at the frame's phase
uniform vec3 u_sun_rgb;

vec3 sunvis_light(vec3 smooth_root, float visibility, vec3 normal) {
    float ndotl = max(dot(normal, u_sun_dir), 0.0);
    return clamp(u_sun_rgb * (ndotl * visibility) + smooth_root * smooth_root, 0.0, 1.0);
}
