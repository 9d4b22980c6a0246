"""GLSL copies of Python definitions agree with them (headless EGL, tiny targets)."""

import numpy as np

from viewer.color import srgb_eotf, srgb_oetf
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


def test_srgb_glsl_matches_python(ctx):
    include = (shader_dir() / "include" / "srgb.glsl").read_text()
    prog = ctx.program(vertex_shader=VERTEX, fragment_shader=FRAGMENT.format(include=include))
    width = 256
    prog["width"].value = width
    quad = ctx.buffer(np.array([-1, -1, 3, -1, -1, 3], dtype="f4"))
    vao = ctx.vertex_array(prog, [(quad, "2f", "in_pos")])
    target = ctx.texture((width, 1), 4, dtype="f4")
    fbo = ctx.framebuffer(color_attachments=[target])
    fbo.use()
    vao.render()
    got = np.frombuffer(fbo.read(components=4, dtype="f4"), dtype="f4").reshape(width, 4)
    x = np.arange(width) / (width - 1)
    assert np.allclose(got[:, 0], srgb_eotf(x), atol=2e-6)
    assert np.allclose(got[:, 1], srgb_oetf(x), atol=2e-6)
    assert np.allclose(got[:, 2], srgb_eotf(x), atol=2e-6)
    assert np.allclose(got[:, 3], srgb_oetf(x), atol=2e-6)
    for obj in (fbo, target, vao, quad, prog):
        obj.release()
