"""The `shadowmap` baseline against an analytic sun shadow of thesis-room's boxes on its floor: no light
along the wall-floor contacts (peter-panning), no shadow on lit floor (acne), no light under a thin
plate."""

from __future__ import annotations

import numpy as np
import pytest

from tests.render.test_modes import shot
from viewer.render.camera import top_down_camera
from viewer.scene import builtin_scene
from viewer.scene.builtin import thesis_room_objects
from viewer.light import toward_sun

SIZE = (400, 400)  # pixels: 0.5 cm of floor each from 2 m up with a 53 degree field of view
HEIGHT_M, FOV_DEG = 2.0, 53.0
MARGIN_M = 0.15  # floor within this of an analytic shadow edge is left out: the PCF's soft edge
BAKED_MARGIN_M = 0.3  # the same against the small bake (128^2 texels over thesis-room)
CONTACT_M = 0.05  # "along the contact line": floor within this of a wall's base


def _boxes(objects) -> list[tuple[np.ndarray, np.ndarray]]:
    """(lo, hi) of each object but the floor: the built-in scenes' boxes."""
    return [(o.positions.min(axis=0).astype(np.float64), o.positions.max(axis=0).astype(np.float64))
            for o in objects if o.name != "floor"]


def _sunlit(points: np.ndarray, toward: np.ndarray, boxes) -> np.ndarray:
    """(P,) bool: the ray from each (P, 3) point toward the sun misses every box (slab test); a point
    inside a box is in shadow."""
    free = np.ones(len(points), bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / toward
        for lo, hi in boxes:
            t0, t1 = (lo - points) * inv, (hi - points) * inv
            near = np.nanmax(np.minimum(t0, t1), axis=1)
            far = np.nanmin(np.maximum(t0, t1), axis=1)
            free &= ~(far > np.maximum(near, 0.0))
    return free


def _floor_points(camera, size) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) world points where each pixel's ray meets the plane z = 0, and (H, W) bool of the
    pixels whose ray meets it in front of the camera."""
    w, h = size
    inv = np.linalg.inv(camera.view_proj(w / h))
    cols, rows = np.meshgrid(np.arange(w) + 0.5, np.arange(h) + 0.5)
    ndc = np.stack([cols / w * 2 - 1, 1 - rows / h * 2, np.ones_like(cols), np.ones_like(cols)], axis=-1)
    far = ndc @ inv.T
    far = far[..., :3] / far[..., 3:]
    eye = camera.eye()
    ray = far - eye
    t = -eye[2] / ray[..., 2]
    return eye + t[..., None] * ray, t > 0


def _ring(radius: float, count: int = 16) -> np.ndarray:
    a = np.linspace(0, 2 * np.pi, count, endpoint=False)
    return np.stack([np.cos(a) * radius, np.sin(a) * radius, np.zeros_like(a)], axis=-1)


def analytic_floor(camera, size, toward, objects, margin=MARGIN_M):
    """Per pixel: (deep_shadow, deep_lit, contact) bool masks of the visible floor, where deep means
    the whole disc of ``margin`` metres around the point has that state, and contact that the point is
    within CONTACT_M of the base of a box."""
    points, ahead = _floor_points(camera, size)
    boxes = _boxes(objects)
    flat = points.reshape(-1, 3)
    lit = np.stack([_sunlit(flat + off, toward, boxes) for off in [np.zeros(3), *_ring(margin)]])
    x, y = flat[:, 0], flat[:, 1]
    on_floor = ahead.reshape(-1) & (np.abs(x) < 5.0) & (np.abs(y) < 5.0)
    # the floor is visible from above wherever no box stands on it (the camera is under the walls' tops
    # and looks down, so only a box's footprint hides the floor)
    for lo, hi in boxes:
        on_floor &= ~((x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1]))
    near_base = np.zeros_like(on_floor)
    for lo, hi in boxes:
        dx = np.maximum(np.maximum(lo[0] - x, x - hi[0]), 0.0)
        dy = np.maximum(np.maximum(lo[1] - y, y - hi[1]), 0.0)
        near_base |= np.hypot(dx, dy) < CONTACT_M
    shape = size[::-1]
    deep_shadow = on_floor & ~lit.any(axis=0)
    deep_lit = on_floor & lit.all(axis=0)
    return deep_shadow.reshape(shape), deep_lit.reshape(shape), (on_floor & near_base).reshape(shape)


def floor_light(renderer, ctx, camera, phase, margin=MARGIN_M):
    """(lum (H, W) float of the light-only frame of `shadowmap`, deep_shadow, deep_lit, contact)."""
    toward = toward_sun(phase, renderer.data.bake_meta["yaw_deg"])
    masks = analytic_floor(camera, SIZE, toward, thesis_room_objects(), margin)
    image, _ = shot(renderer, "shadowmap", ctx, size=SIZE, camera=camera, phase=phase, light_only=True)
    return (image.mean(axis=2), *masks)


OPEN_FLOOR = (3.5, -3.5, 0.0)  # a view of floor mostly in the sun at both phases (the cube shades the rest)
# the north-west corner of thesis-room: both walls stand on the floor and shade it at both phases
CORNERS = [(-3.0, 4.4, 0.0), (-4.4, 2.0, 0.0), (-4.3, 4.3, 0.0)]


@pytest.mark.parametrize("centre", CORNERS)
@pytest.mark.parametrize("phase", [0.65, 0.8417])  # 13:48 and 16:06, where a dotted line of light showed
def test_no_light_along_a_shadowed_wall_floor_contact(renderer, ctx, phase, centre):
    lum_open, _, open_lit, _ = floor_light(renderer, ctx, top_down_camera(OPEN_FLOOR, HEIGHT_M, FOV_DEG), phase)
    assert open_lit.mean() > 0.5
    lum, deep_shadow, deep_lit, contact = floor_light(renderer, ctx, top_down_camera(centre, HEIGHT_M, FOV_DEG),
                                                      phase)
    assert (deep_shadow & contact).sum() > 300  # the contact line is in view and in shadow
    dark, bright = np.median(lum[deep_shadow]), np.median(lum_open[open_lit])
    assert bright - dark > 40  # the sun is up and there is a shadow to tell apart
    threshold = dark + 0.25 * (bright - dark)  # a quarter of the way from shadowed to lit
    leaks = (lum > threshold) & deep_shadow
    assert int((leaks & contact).sum()) == 0, "lit pixels along the contact line"
    assert int(leaks.sum()) == 0, "lit pixels in the walls' shadow"
    assert int((lum[deep_lit] <= threshold).sum()) == 0, "shadow (acne) on lit floor"
    assert int((lum_open[open_lit] <= threshold).sum()) == 0, "shadow (acne) on lit floor"


def nearest_light(renderer, ctx, camera, phase):
    image, _ = shot(renderer, "nearest", ctx, size=SIZE, camera=camera, phase=phase, light_only=True)
    return image.mean(axis=2)


# baked samples (16 a cycle: 6:45, 9:00, 13:30, 15:45): the sun low to high, where `nearest` is the bake
# itself, the same lighting model with the bake's shadow rays (the small bake has no bounce light)
@pytest.mark.parametrize("sample", [1, 4, 10, 13])
@pytest.mark.parametrize("centre", CORNERS + [OPEN_FLOOR])
def test_the_floor_away_from_shadow_edges_is_the_bakes(renderer, ctx, sample, centre):
    phase = sample / renderer.data.samples
    camera = top_down_camera(centre, HEIGHT_M, FOV_DEG)
    # the small bake's texels are ~8 cm: its shadow edges are that much softer than the map's
    lum, deep_shadow, deep_lit, _ = floor_light(renderer, ctx, camera, phase, margin=BAKED_MARGIN_M)
    baked = nearest_light(renderer, ctx, camera, phase)
    for name, mask in (("shadowed", deep_shadow), ("lit", deep_lit)):
        if mask.sum() > 1000:
            diff = np.abs(lum - baked)[mask]
            assert diff.max() <= 2 and diff.mean() <= 0.5, (name, diff.max(), diff.mean())  # measured 1.3, 0.22


# --- thin objects: a plate 5 mm thick and a single-sided sheet cast their whole shadows -------------------

PLATE_BOX = (np.array([-0.5, -0.5, 0.3]), np.array([0.5, 0.5, 0.305]))  # 5 mm thick, 30 cm up
SHEET = (np.array([0.8, -0.4, 0.25]), np.array([1.4, 0.4, 0.25]))  # one quad facing up (no thickness)


def _thin_scene_obj(path) -> None:
    """An OBJ (z up) of a 6 x 6 m floor, a closed thin box and a single-sided sheet above it."""
    lo, hi = PLATE_BOX
    x0, y0, z0 = lo
    x1, y1, z1 = hi
    v = [(-3, -3, 0), (3, -3, 0), (3, 3, 0), (-3, 3, 0)]
    v += [(x, y, z) for z in (z0, z1) for (x, y) in ((x0, y0), (x1, y0), (x1, y1), (x0, y1))]
    s0, s1 = SHEET
    v += [(s0[0], s0[1], s0[2]), (s1[0], s0[1], s0[2]), (s1[0], s1[1], s0[2]), (s0[0], s1[1], s0[2])]
    f = [(1, 2, 3), (1, 3, 4)]
    box = [(5, 8, 7), (5, 7, 6), (9, 10, 11), (9, 11, 12), (5, 6, 10), (5, 10, 9), (6, 7, 11), (6, 11, 10),
           (7, 8, 12), (7, 12, 11), (8, 5, 9), (8, 9, 12)]
    f += box + [(13, 14, 15), (13, 15, 16)]
    path.write_text("".join(f"v {x} {y} {z}\n" for x, y, z in v) + "".join(f"f {a} {b} {c}\n" for a, b, c in f))


@pytest.fixture(scope="module")
def thin_renderer(gl_context, tmp_path_factory):
    from tests.conftest import make_current, make_view_data, run_cli
    from viewer.bake.bakefile import read_bake
    from viewer.render.renderer import Renderer
    from viewer.scene import load_scene

    folder = tmp_path_factory.mktemp("thin")
    obj, bake = folder / "thin.obj", folder / "thin.npz"
    _thin_scene_obj(obj)
    proc = run_cli("bake", "--scene", obj, "--resolution", "64", "--samples", "8", "--bounces", "0",
                   "--sky-rays", "8", "--quiet", "--out", bake)
    assert proc.returncode == 0, proc.stderr
    meta, arrays = read_bake(bake)
    make_current(gl_context)
    r = Renderer(gl_context, make_view_data(meta, arrays, keep=8, scene=load_scene(str(obj))))
    yield r
    r.release()


@pytest.mark.parametrize("phase", [0.3, 0.5, 0.65, 0.8417])
def test_no_light_under_thin_objects(thin_renderer, ctx, phase):
    toward = toward_sun(phase, thin_renderer.data.bake_meta["yaw_deg"])
    camera = top_down_camera((0.4, 0.0, 0.0), height=0.2, fov_deg=120.0)  # under both: the whole shadows
    image, _ = shot(thin_renderer, "shadowmap", ctx, size=SIZE, camera=camera, phase=phase, light_only=True)
    lum = image.mean(axis=2)
    points, ahead = _floor_points(camera, SIZE)
    flat = points.reshape(-1, 3)
    boxes = [PLATE_BOX, (SHEET[0] - [0, 0, 1e-4], SHEET[1] + [0, 0, 1e-4])]  # a slab test needs a thickness
    lit = np.stack([_sunlit(flat + off, toward, boxes) for off in [np.zeros(3), *_ring(0.05)]])
    x, y = flat[:, 0], flat[:, 1]
    seen = ahead.reshape(-1) & (np.abs(x) < 3) & (np.abs(y) < 3)  # the camera is under both objects
    shadow = (seen & ~lit.any(axis=0)).reshape(lum.shape)
    sunny = (seen & lit.all(axis=0)).reshape(lum.shape)
    assert shadow.sum() > 2000 and sunny.sum() > 2000  # both objects' shadows show beside them
    dark, bright = np.median(lum[shadow]), np.median(lum[sunny])
    assert bright - dark > 40
    threshold = dark + 0.25 * (bright - dark)
    assert int((lum[shadow] > threshold).sum()) == 0, "light under a thin object"
    assert int((lum[sunny] <= threshold).sum()) == 0, "shadow on lit floor"


@pytest.mark.parametrize("phase", [0.1, 0.65])
def test_the_gathered_and_the_fetched_filter_agree(renderer, ctx, phase):
    from viewer import constants

    if "GL_ARB_texture_gather" not in ctx.extensions:
        pytest.skip("no textureGather here: the fetched filter is the only one")
    mode = renderer.mode("shadowmap")
    gathered, _ = shot(renderer, "shadowmap", ctx, phase=phase, light_only=True)
    own = mode.prog
    mode.prog = renderer.scene_program("shadowmap", {"PCF_RADIUS": constants.PCF_RADIUS, "NO_SHADOW_GATHER": 1})
    try:
        fetched, _ = shot(renderer, "shadowmap", ctx, phase=phase, light_only=True)
    finally:
        mode.prog = own
    assert np.abs(gathered - fetched).max() <= 1 and (gathered != fetched).mean() < 1e-3
