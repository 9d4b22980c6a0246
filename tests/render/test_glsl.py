"""GLSL copies of Python definitions agree with them (headless EGL, tiny targets)."""

import numpy as np

from viewer.color import srgb_eotf, srgb_oetf
from viewer.render.gl import release_framebuffer
from viewer.resources import shader_dir

VERTEX = """
#version 330
in vec2 in_pos;
void main() { gl_Position = vec4(in_pos, 0.0, 1.0); }
"""

FRAGMENT = """
#version 330
uniform int width;
out vec4 result;
{include}
void main() {{
    float x = (floor(gl_FragCoord.x)) / float(width - 1);
    result = vec4(srgb_eotf(x), srgb_oetf(x), srgb_eotf(vec3(x)).g, srgb_oetf(vec3(x)).b);
}}
"""


def render_row(ctx, fragment_source: str, width: int, uniforms: dict) -> np.ndarray:
    """Run a fragment shader over a (width x 1) float target; returns (width, 4) float32."""
    prog = ctx.program(vertex_shader=VERTEX, fragment_shader=fragment_source)
    for name, value in dict(uniforms, width=width).items():
        prog[name].value = value
    quad = ctx.buffer(np.array([-1, -1, 3, -1, -1, 3], dtype="f4"))
    vao = ctx.vertex_array(prog, [(quad, "2f", "in_pos")])
    target = ctx.texture((width, 1), 4, dtype="f4")
    fbo = ctx.framebuffer(color_attachments=[target])
    fbo.use()
    vao.render()
    out = np.frombuffer(fbo.read(components=4, dtype="f4"), dtype="f4").reshape(width, 4).copy()
    release_framebuffer(fbo)
    for obj in (target, vao, quad, prog):
        obj.release()
    return out


def test_srgb_glsl_matches_python(ctx):
    include = (shader_dir() / "include" / "srgb.glsl").read_text()
    width = 256
    got = render_row(ctx, FRAGMENT.format(include=include), width, {})
    x = np.arange(width) / (width - 1)
    assert np.allclose(got[:, 0], srgb_eotf(x), atol=2e-6)
    assert np.allclose(got[:, 1], srgb_oetf(x), atol=2e-6)
    assert np.allclose(got[:, 2], srgb_eotf(x), atol=2e-6)
    assert np.allclose(got[:, 3], srgb_oetf(x), atol=2e-6)


PROBE_FRAGMENT = """
#version 330
uniform int width;
uniform float u_x;
uniform float u_a;
out vec4 result;
{include}
void main() {{
    int k = int(floor(gl_FragCoord.x));
    float x = float(k) / float(width - 1);
    result = vec4(dct_weight(u_x, k, NUM_SAMPLES), contrast_curve(x, u_a), contrast_curve(vec3(x), u_a).b, 0.0);
}}
"""


def render_probe(ctx, width, index, a, n):
    from viewer.render.gl import _resolve_includes

    include = _resolve_includes('#include "dct.glsl"\n#include "sigmoid.glsl"\n')
    source = PROBE_FRAGMENT.format(include=include).replace("#version 330", f"#version 330\n#define NUM_SAMPLES {n}")
    return render_row(ctx, source, width, {"u_x": index, "u_a": a})


def test_dct_weights_and_sigmoid_glsl_match_python(ctx):
    from viewer.codec.dct import weights
    from viewer.codec.sigmoid import contrast_a, sigmoid

    n, width = 128, 64
    for index in (0.0, 17.25, 63.5, 127.9):
        for hour in (6.0, 9.5, 12.0, 16.0):
            for curve in ("monotone", "thesis"):
                got = render_probe(ctx, width, index, float(contrast_a(hour, curve)), n)
                assert np.allclose(got[:, 0], weights(index, n, width), atol=2e-6)
                x = np.arange(width) / (width - 1)
                assert np.allclose(got[:, 1], sigmoid(x, hour, curve), atol=2e-6)
                assert np.allclose(got[:, 2], sigmoid(x, hour, curve), atol=2e-6)


def test_an_include_is_pasted_once_per_program():
    """shading.glsl includes srgb.glsl: a program that includes both (sunvis_texels.glsl does) gets one
    copy, which GLSL requires (a function defined twice does not compile); a cycle is still an error."""
    from viewer.render.gl import _resolve_includes, shader_source

    text = _resolve_includes('#include "srgb.glsl"\n#include "shading.glsl"\n#include "srgb.glsl"\n')
    assert text.count("float srgb_eotf(float v)") == 1 and "vec4 shade_linear" in text
    for stage in ("VERTEX_SHADER", "FRAGMENT_SHADER"):
        assert shader_source("sunvis_texels", stage).count("float srgb_oetf(float x)") <= 1
