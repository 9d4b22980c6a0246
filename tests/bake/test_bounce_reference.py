"""Bounce light against an independent path tracer (tests/pathtrace.py).

a. the reference tracer itself on closed forms (furnace, form factors, one sun bounce);
b. the bake's bounce light (bakes with bounces B minus bounces 0) against the reference's
   bounce terms at the same texel points of thesis-room, lit and shadowed texels apart;
c. a sealed room split by a wall thinner than a texel, the sun in through a roof opening on
   one side only: no light on the other side, bounce light on the lit side.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.pathtrace import Reference, box_inward, quad_triangles, rectangle_form_factor
from viewer import constants
from viewer.color import decode_u8
from viewer.light import sky_scale, toward_sun

SUN = np.asarray(constants.SUN_RGB)
SKY = np.asarray(constants.SKY_RGB)


# --- a. the reference on closed forms --------------------------------------------------------

def _points_on(tri, faces, rng):
    uv = rng.random((len(faces), 2))
    flip = uv.sum(axis=1) > 1
    uv[flip] = 1 - uv[flip]
    t = tri[faces]
    return t[:, 0] + uv[:, :1] * (t[:, 1] - t[:, 0]) + uv[:, 1:] * (t[:, 2] - t[:, 0])


def test_reference_furnace():
    """Closed box, albedo a (a different one per channel), exitance E0 on every face:
    E = E0 (1 - a^(B+1)) / (1 - a) at every point, for every B. The sun and the sky are on
    but cannot get in. Every path stays inside, so the estimate is exact (no noise)."""
    tri = box_inward((-1.0, -2.0, 0.0), (1.5, 1.0, 2.0))
    a, e0 = np.array([0.3, 0.6, 0.9]), 0.1
    ref = Reference(tri, a, e0)
    rng = np.random.default_rng(3)
    faces = rng.integers(0, len(tri), 300)
    paths = ref.trace(_points_on(tri, faces, rng), ref.face_normal[faces], 32, 6)
    assert all(not e.any() for e in paths.escape), "a ray left the closed box"
    mean, _ = paths.irradiance(0.3)
    for b in range(7):
        expected = e0 * (1 - a ** (b + 1)) / (1 - a)
        np.testing.assert_allclose(mean[:, :b + 1].sum(axis=1), np.broadcast_to(expected, (300, 3)), rtol=1e-9)


def test_reference_rectangle_form_factor():
    """A point under an emitting rectangle (exitance 1, albedo 0), off-centre: E = F (form factor
    of a parallel rectangle, by superposition of corner rectangles); the sky sees the rest, 1 - F."""
    h, x0, x1, y0, y1 = 1.0, -0.3, 1.2, 0.2, 0.9
    rect = quad_triangles([(x0, y0, h), (x0, y1, h), (x1, y1, h), (x1, y0, h)])  # facing -z
    ref = Reference(rect, 0.0, 1.0)
    paths = ref.trace(np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), 200_000, 0, seed=5)
    f = rectangle_form_factor(x0, x1, y0, y1, h)
    mean, err = paths.irradiance(0.5, sun_strength=0.0, sky_strength=0.0)
    assert abs(mean[0, 0, 0] - f) < 4 * err[0, 0, 0] + 1e-12
    assert abs(mean[0, 0, 0] / f - 1) < 0.01
    mean, err = paths.irradiance(0.5, sun_strength=0.0, sky_strength=1.0)
    np.testing.assert_allclose(mean[0, 0], f + SKY * (1 - f), rtol=0.01)


@pytest.mark.parametrize("phase", [0.2, 0.45])
def test_reference_one_sun_bounce(phase):
    """A rectangle of albedo rho facing the sun squarely (irradiance SUN + S SKY sky_scale: it sees
    the whole sky), and a point in front of its centre at distance h facing it (a point, not
    geometry): direct = sky * (1 - F) (no sun: it faces away), one bounce = rho F (SUN + sky),
    nothing more with more bounces."""
    s = toward_sun(phase)
    t = np.cross(s, [0.0, 0.0, 1.0])
    t /= np.linalg.norm(t)
    b = np.cross(s, t)
    half_a, half_b, h, rho = 0.8, 0.5, 0.7, np.array([0.2, 0.5, 0.8])
    corners = [half_a * i * t + half_b * j * b for i, j in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
    rect = quad_triangles(corners)
    n = np.cross(rect[0, 1] - rect[0, 0], rect[0, 2] - rect[0, 0])
    if n @ s < 0:
        rect = rect[:, [0, 2, 1]]
    ref = Reference(rect, rho)
    x = (h * s)[None]
    paths = ref.trace(x, -s[None], 200_000, 3, seed=7)
    mean, err = paths.irradiance(phase)
    f = 4 * rectangle_form_factor(0, half_a, 0, half_b, h)
    sky = SKY * float(sky_scale(phase))
    np.testing.assert_allclose(mean[0, 0], sky * (1 - f), rtol=0.01)
    np.testing.assert_allclose(mean[0, 1], rho * f * (SUN + sky), rtol=0.015)
    assert np.all(np.abs(mean[0, 1] - rho * f * (SUN + sky)) < 4 * err[0, 1] + 1e-12)
    assert not mean[0, 2:].any()


def test_reference_sun_occlusion():
    """The sun at a point: SUN max(n.s, 0) when nothing is in the way, 0 under a blocker."""
    phase = 0.35
    s = toward_sun(phase)
    blocker = quad_triangles([(-1, -1, 1), (1, -1, 1), (1, 1, 1), (-1, 1, 1)])
    ref = Reference(blocker, 0.0)
    below = -s / s[2] * 1.0 + [0, 0, 1.0]  # the point whose ray toward the sun meets the blocker's centre
    beside = below + [5.0, 0.0, 0.0]
    paths = ref.trace(np.stack([below, beside]), np.array([[0, 0, 1.0], [0, 0, 1.0]]), 16, 0)
    mean, _ = paths.irradiance(phase, sky_strength=0.0)
    np.testing.assert_allclose(mean[0, 0], 0.0)
    np.testing.assert_allclose(mean[1, 0], SUN * s[2], rtol=1e-12)


# --- b. the bake against the reference on thesis-room ---------------------------------------

BOUNCES = 3
PHASES = (2, 5, 8, 12)  # sample indices of a 16-sample bake: p = 0.125, 0.3125, 0.5, 0.75
REF_PATHS = 512
REL_TOL = 0.05  # mean bounce light over a group of texels, per channel


def _interior_texels(mask, chart, margin: int):
    """(y, x) of covered texels whose (2 margin + 1)^2 neighbourhood is covered and of one chart."""
    h, w = mask.shape
    ok = mask.copy()
    for dy in range(-margin, margin + 1):
        for dx in range(-margin, margin + 1):
            m = np.zeros_like(mask)
            c = np.full(chart.shape, -2)
            ys, yd = slice(max(dy, 0), h + min(dy, 0)), slice(max(-dy, 0), h + min(-dy, 0))
            xs, xd = slice(max(dx, 0), w + min(dx, 0)), slice(max(-dx, 0), w + min(-dx, 0))
            m[yd, xd] = mask[ys, xs]
            c[yd, xd] = chart[ys, xs]
            ok &= m & (c == chart)
    return np.argwhere(ok)


def _bake(scene, bounces, resolution=128, samples=16):
    from viewer.bake import BakeSettings, bake

    return bake(scene, BakeSettings(resolution=resolution, samples=samples, bounces=bounces, sky_strength=1.0),
                progress=False)


@pytest.fixture(scope="module")
def thesis_room():
    from viewer.scene.builtin import builtin_scene

    scene = builtin_scene("thesis-room")
    direct = _bake(scene, 0)
    bounced = _bake(scene, BOUNCES)
    arrays = direct.arrays
    texels = _interior_texels(arrays["mask"], arrays["chart"], margin=2)
    pick = texels[np.random.default_rng(11).choice(len(texels), size=min(400, len(texels)), replace=False)]
    y, x = pick[:, 0], pick[:, 1]
    ref = Reference.from_scene(scene)
    paths = ref.trace(arrays["position"][y, x], arrays["normal"][y, x], REF_PATHS, BOUNCES, seed=13)
    # Texels inside geometry (the floor under the cube, which has no bottom face): never seen, their
    # value is whatever the bake fills in; the reference's rays from them hit back faces.
    outside = paths.backface < 0.05
    return scene, ref, direct, bounced, (y, x), paths, outside


def _sun_groups(ref, arrays, y, x, phase, yaw):
    """Per texel: sun visible at its centre point, and whether the sun's visibility is the same at the
    centre and at the midpoints toward its four neighbours (not on a shadow edge)."""
    pos, nor = arrays["position"], arrays["normal"]
    centre = ref.sun_visible(pos[y, x], nor[y, x], phase, yaw)
    same = np.ones_like(centre)
    for dy, dx in ((-1, 0), (1, 0), (0, -1), (0, 1)):
        mid = 0.5 * (pos[y, x].astype(np.float64) + pos[y + dy, x + dx])
        same &= ref.sun_visible(mid, nor[y, x], phase, yaw) == centre
    return centre, same


def test_reference_direct_matches_bake(thesis_room):
    """Units first: the reference's direct term (sun + sky) and the bake without bounces agree at
    the same texels, mean over the lit and the shadowed texels per channel within 2 %. Left out:
    texels on a shadow edge (the bake averages the sun over the texel's square, the reference takes
    its centre point) and texels inside geometry."""
    scene, ref, direct, _, (y, x), paths, outside = thesis_room
    yaw = float(direct.meta["yaw_deg"])
    report, failures = [], []
    for i in PHASES:
        phase = float(direct.arrays["phase"][i])
        mean, _ = paths.irradiance(phase, yaw_deg=yaw)
        visible, clean = _sun_groups(ref, direct.arrays, y, x, phase, yaw)
        baked = decode_u8(direct.arrays["samples"][i][y, x]).astype(np.float64)
        for name, sel in (("lit", visible), ("shadowed", ~visible)):
            sel = sel & clean & outside
            if sel.sum() < 20:
                continue
            r, b = mean[sel, 0].mean(axis=0), baked[sel].mean(axis=0)
            rel = b / r - 1
            report.append(f"p={phase:.4f} {name:8s} n={sel.sum():3d} bake {np.round(b, 4)} ref {np.round(r, 4)} "
                          f"rel {np.round(rel, 4)}")
            if np.abs(rel).max() > 0.02:
                failures.append(report[-1])
    print("\n".join(report))
    assert not failures, "direct light differs from the reference:\n" + "\n".join(failures)


def test_bake_bounce_matches_reference(thesis_room):
    """The bounce light of the bake against the reference's terms with 1..B reflections at the same
    texel points, per phase and group (sun visible at the centre or not), mean per channel within
    REL_TOL (+ 4 standard errors of the reference's mean).

    The bake's bounce light at a texel = its B-bounce sample decoded minus its direct light, the
    direct light computed exactly from the bake's own terms (SUN max(n.s, 0) V + SKY V_sky sky_scale,
    V_sky the bake's `sky_visibility`, V = the reference's 0/1 sun visibility): not the 0-bounce
    sample, whose 8-bit rounding is the same for every texel of a uniformly lit surface and would
    bias a group mean by up to half a code. Left out: texels on a shadow edge (V not 0/1 in the
    bake), inside geometry, or clipped (code 255) in the bounce bake. The bounce bake's own rounding
    is dithered by the bounce light's variation over the texels; the difference of the two codes is
    reported too."""
    scene, ref, direct, bounced, (y, x), paths, outside = thesis_room
    yaw = float(direct.meta["yaw_deg"])
    normal = direct.arrays["normal"][y, x].astype(np.float64)
    sky_vis = direct.arrays["sky_visibility"][y, x].astype(np.float64)
    report, failures = [], []
    for i in PHASES:
        phase = float(direct.arrays["phase"][i])
        mean, err = paths.irradiance(phase, yaw_deg=yaw)
        visible, clean = _sun_groups(ref, direct.arrays, y, x, phase, yaw)
        s = toward_sun(phase, yaw)
        e0 = (np.maximum(normal @ s, 0) * visible)[:, None] * SUN + (sky_vis * float(sky_scale(phase)))[:, None] * SKY
        codes = bounced.arrays["samples"][i][y, x]
        bake_bounce = decode_u8(codes).astype(np.float64) - e0
        code_diff = decode_u8(codes).astype(np.float64) - decode_u8(direct.arrays["samples"][i][y, x])
        ref_bounce = mean[:, 1:].sum(axis=1)
        ref_err = np.sqrt((err[:, 1:] ** 2).sum(axis=1))
        unclipped = (codes < 255).all(axis=1)
        for name, sel in (("lit", visible), ("shadowed", ~visible)):
            sel = sel & clean & unclipped & outside
            if sel.sum() < 20:
                continue
            r, b = ref_bounce[sel].mean(axis=0), bake_bounce[sel].mean(axis=0)
            se = np.sqrt((ref_err[sel] ** 2).sum(axis=0)) / sel.sum()
            rel = b / r - 1
            rel_codes = code_diff[sel].mean(axis=0) / r - 1
            rms = np.sqrt(((bake_bounce[sel] - ref_bounce[sel]) ** 2).mean(axis=0)) / r
            report.append(f"p={phase:.4f} {name:8s} n={sel.sum():3d} bake {np.round(b, 4)} ref {np.round(r, 4)} "
                          f"(+-{np.round(se, 4)}) rel {np.round(rel, 3)} (code difference: {np.round(rel_codes, 3)}) "
                          f"per-texel rms/mean {np.round(rms, 2)}")
            if np.any(np.abs(b - r) > REL_TOL * r + 4 * se):
                failures.append(report[-1])
    print("\n".join(report))
    assert not failures, "bounce light differs from the reference:\n" + "\n".join(failures)


def test_bounce_adds_light(thesis_room):
    """Bounces only ever add light: no texel of the bounce bake is darker than without (beyond a code of rounding)."""
    direct, bounced = thesis_room[2:4]
    mask = direct.arrays["mask"]
    a = direct.arrays["samples"][:, mask].astype(np.int16)
    b = bounced.arrays["samples"][:, mask].astype(np.int16)
    assert (b - a).min() >= -1


# --- c. no leak through a wall thinner than a texel ---------------------------------------------

ROOM_LO, ROOM_HI = (-4.0, -2.0, 0.0), (4.0, 2.0, 3.0)
WALL_HALF = 0.01  # the thin wall: x in [-0.01, 0.01], floor to ceiling, wall to wall
HOLE = (1.5, 3.0, -1.0, 1.0)  # roof opening over the lit side (x > 0): x0, x1, y0, y1
LEAK_BOUND = 1e-3  # linear light: ~ sRGB code 3; the exact answer on the dark side is 0


def leak_room_objects(wall_x: float = 0.0, wall_half: float = WALL_HALF):
    """A sealed room, every face facing inward, split at x = wall_x by a wall 2 wall_half thick (two
    faces, its ends and top closed by the room's walls and ceiling, standing on the floor, whose
    one chart runs under it; wall_half 0: one quad facing the lit side, for a double-sided
    material), a roof opening over x > wall_x + wall_half only."""
    from viewer.scene.builtin import _object_from_quads

    x0, y0, z0 = ROOM_LO
    x1, y1, z1 = ROOM_HI
    hx0, hx1, hy0, hy1 = HOLE
    w = wall_half
    white = (0.7, 0.7, 0.7)

    def facing(corners, inside):
        """The quad's corners wound counter-clockwise seen from the point ``inside``."""
        p = np.asarray(corners, dtype=np.float64)
        n = np.cross(p[1] - p[0], p[2] - p[0])
        return corners if np.dot(n, np.asarray(inside) - p[0]) > 0 else corners[::-1]

    centre = (0.0, 0.0, 1.5)

    def rect_z(ax, bx, ay, by, z):
        return facing([(ax, ay, z), (bx, ay, z), (bx, by, z), (ax, by, z)], centre)

    def rect_x(x, inside):
        return facing([(x, y0, z0), (x, y1, z0), (x, y1, z1), (x, y0, z1)], inside)

    def rect_y(y):
        return facing([(x0, y, z0), (x1, y, z0), (x1, y, z1), (x0, y, z1)], centre)

    return [
        _object_from_quads("floor", [rect_z(x0, x1, y0, y1, z0)], white),
        _object_from_quads("ceiling", [rect_z(x0, hx0, y0, y1, z1), rect_z(hx1, x1, y0, y1, z1),
                                       rect_z(hx0, hx1, y0, hy0, z1), rect_z(hx0, hx1, hy1, y1, z1)], white),
        _object_from_quads("walls", [rect_x(x0, centre), rect_x(x1, centre), rect_y(y0), rect_y(y1)], white),
        _object_from_quads("thin-wall", [rect_x(wall_x + w, (2.0, 0.0, 1.5))] if w == 0 else
                           [rect_x(wall_x - w, (-2.0, 0.0, 1.5)), rect_x(wall_x + w, (2.0, 0.0, 1.5))], white),
    ]


@pytest.fixture(scope="module")
def leak_room():
    from viewer.scene.builtin import scene_from_objects

    scene = scene_from_objects("leak-room", leak_room_objects(), source="test:leak-room")
    return scene, _bake(scene, 0), _bake(scene, BOUNCES)


def test_leak_room_reference_is_sealed(leak_room):
    """The scene itself: the reference finds exactly no light on the dark side, some on the lit side."""
    scene, direct, _ = leak_room
    a = direct.arrays
    texel = 1.0 / direct.stats.texels_per_metre
    assert 2 * WALL_HALF < texel / 2, f"the wall ({2 * WALL_HALF} m) must be thinner than a texel ({texel:.3f} m)"
    # chart-interior texels: a texel on a chart's border has its point on the room's edge, where an
    # origin offset along one face's normal lies in the other face's plane and a ray can slip out
    ys, xs = _interior_texels(a["mask"], a["chart"], margin=1).T
    pos, nor = a["position"][ys, xs], a["normal"][ys, xs]
    rng = np.random.default_rng(2)
    dark = np.flatnonzero(pos[:, 0] < -WALL_HALF - 1.5 * texel)
    lit = np.flatnonzero(pos[:, 0] > WALL_HALF + 1.5 * texel)
    pick = np.concatenate([rng.choice(dark, 150, replace=False), rng.choice(lit, 150, replace=False)])
    paths = Reference.from_scene(scene).trace(pos[pick], nor[pick], 128, BOUNCES, seed=3)
    for i in (3, 6, 8):
        mean, _ = paths.irradiance(float(a["phase"][i]), yaw_deg=float(direct.meta["yaw_deg"]))
        assert not mean[:150].any()
        assert mean[150:, 1:].sum(axis=1).mean() > 0.01


def _dark_side_failure(name, result, dark_face, texel):
    """None, or what leaked: the most light at any sample and channel on covered texels whose centre
    is more than one texel from the wall's dark face (x < dark_face - 1 texel: the texel's whole
    square is half a texel or more away, so no jittered point, straddling texel or fill from an
    invalid texel under the wall reaches it), with the worst texel and the maxima by distance."""
    a = result.arrays
    x = a["position"][..., 0]
    dark = a["mask"] & (x < dark_face - 1.0 * texel)
    light = decode_u8(a["samples"][:, dark]).max(axis=(0, 2))  # per texel, the most over samples and channels
    if light.max() <= LEAK_BOUND:
        return None
    away = (dark_face - x[dark]) / texel  # texels between the centre and the wall's dark face
    rings = [f"{lo}-{lo + 1} texels: max {light[(away >= lo) & (away < lo + 1)].max(initial=0):.4f}"
             for lo in range(1, 6)]
    worst = np.argmax(light)
    return (f"{name}: light on the dark side, max {light.max():.4f} at {np.round(a['position'][dark][worst], 3)} "
            f"({away[worst]:.2f} texels from the wall; bound {LEAK_BOUND}); by distance: " + "; ".join(rings))


def test_no_leak_through_thin_wall(leak_room):
    """Dark side, texel centres more than one texel from the wall: no light at any sample, with or
    without bounces; lit side: the bounce bake adds light. (Without the denoise's links, its box
    carried lit floor texels across the wall: 0.044 at 1-2 texels.)"""
    scene, direct, bounced, = leak_room
    texel = 1.0 / direct.stats.texels_per_metre
    for name, r in (("direct", direct), ("bounces", bounced)):
        failure = _dark_side_failure(name, r, -WALL_HALF, texel)
        if failure:
            pytest.fail(failure)
    a, b = direct.arrays, bounced.arrays
    lit = a["mask"] & (a["position"][..., 0] > WALL_HALF + 1.0 * texel)
    gain = decode_u8(b["samples"][:, lit]).astype(np.float64) - decode_u8(a["samples"][:, lit])
    assert gain[3:14].mean() > 0.01


def _leak_scene(wall_x: float, wall_half: float):
    """The leak room as a Scene; wall_half 0: the wall is one double-sided quad (zero thickness)."""
    from viewer.scene.model import Material, ObjectInfo, SceneBuilder

    builder = SceneBuilder("leak-room", "test:leak-room", up="z", options={"format": "test", "name": "leak-room"})
    for obj in leak_room_objects(wall_x, wall_half):
        index = builder.add_object(ObjectInfo(name=obj.name, mesh=obj.name))
        material = builder.add_material(Material(name=obj.name, base_color=(*obj.albedo, 1.0),
                                                 double_sided=obj.name == "thin-wall" and wall_half == 0))
        builder.add_triangles(index, material, obj.positions, obj.faces, obj.normals)
    return builder.build()


@pytest.mark.parametrize("wall_x, wall_half", [(0.03, WALL_HALF), (-0.04, WALL_HALF), (0.05, 0.15), (0.03, 0.0)],
                         ids=["thin-straddler-lit", "thin-straddler-dark", "thick-wall-foot", "double-sided-plane"])
def test_no_leak_through_a_wall_off_the_texel_grid(wall_x, wall_half):
    """The leak room with its wall elsewhere on the texel grid (12 cm texels): 2 cm walls whose
    straddling texels (jittered points on both sides) have their centre on the lit side (gather hits
    on their dark part must not read their light: measured 0.0033 at 1-2 texels without that) or on
    the dark side (the denoise must not average them: 0.0086), a wall 30 cm thick standing on the
    floor, whose chart runs under its foot (texels there are inside geometry), and a wall of zero
    thickness (one double-sided quad): no light on the dark side with bounces (the bake before
    these fixes: 0.042, 0.047, 0.032, 0.060)."""
    scene = _leak_scene(wall_x, wall_half)
    bounced = _bake(scene, BOUNCES)
    texel = 1.0 / bounced.stats.texels_per_metre
    failure = _dark_side_failure("bounces", bounced, wall_x - wall_half, texel)
    assert failure is None, failure
    lit = bounced.arrays["mask"] & (bounced.arrays["position"][..., 0] > wall_x + wall_half + texel)
    assert decode_u8(bounced.arrays["samples"][:, lit]).mean() > 0.01


def test_leak_room_bounce_matches_reference(leak_room):
    """Multiple bounces where they matter: in the closed room most bounce light has bounced more than
    once (the bake's meta puts the bounces at ~0.28, 0.19, 0.13 of the light). Lit side, chart-interior
    texels more than 3 texels from the thin wall, texels of the sun patch's edge left out: the bake's
    bounce light (its B-bounce sample minus its exact direct terms, as on thesis-room) against the
    reference's, mean per channel within REL_TOL."""
    scene, direct, bounced = leak_room
    a = direct.arrays
    texel = 1.0 / direct.stats.texels_per_metre
    yaw = float(direct.meta["yaw_deg"])
    ys, xs = _interior_texels(a["mask"], a["chart"], margin=2).T
    keep = a["position"][ys, xs, 0] > WALL_HALF + 3 * texel
    ys, xs = ys[keep], xs[keep]
    pick = np.random.default_rng(5).choice(len(ys), 300, replace=False)
    y, x = ys[pick], xs[pick]
    ref = Reference.from_scene(scene)
    paths = ref.trace(a["position"][y, x], a["normal"][y, x], REF_PATHS, BOUNCES, seed=17)
    normal = a["normal"][y, x].astype(np.float64)
    sky_vis = a["sky_visibility"][y, x].astype(np.float64)
    report, failures = [], []
    for i in (4, 8, 12):
        phase = float(a["phase"][i])
        mean, err = paths.irradiance(phase, yaw_deg=yaw)
        visible, clean = _sun_groups(ref, a, y, x, phase, yaw)
        s = toward_sun(phase, yaw)
        e0 = (np.maximum(normal @ s, 0) * visible)[:, None] * SUN + (sky_vis * float(sky_scale(phase)))[:, None] * SKY
        codes = bounced.arrays["samples"][i][y, x]
        sel = clean & (codes < 255).all(axis=1) & (paths.backface < 0.05)
        b = (decode_u8(codes).astype(np.float64) - e0)[sel].mean(axis=0)
        r = mean[sel, 1:].sum(axis=1).mean(axis=0)
        se = np.sqrt((err[sel, 1:] ** 2).sum(axis=(0, 1))) / sel.sum()
        report.append(f"p={phase:.4f} n={sel.sum()} bake {np.round(b, 4)} ref {np.round(r, 4)} (+-{np.round(se, 4)}) "
                      f"rel {np.round(b / r - 1, 3)}")
        if np.any(np.abs(b - r) > REL_TOL * r + 4 * se):
            failures.append(report[-1])
    print("\n".join(report))
    assert not failures, "bounce light differs from the reference:\n" + "\n".join(failures)


def test_segments_pass_their_own_chart_and_its_back_copy_but_not_a_wall():
    """raytrace.segments_blocked: a floor (chart 0) bent down by 20 degrees along x = 0 (a convex
    ridge), its double-sided back copy (chart 1, the twin of chart 0), a wall (chart 2) at x = 2.
    A segment between points 1 mm above the two facets dips under the ridge: it crosses faces of
    charts 0 and 1 and is not blocked; one across the wall is. With only the back copy in place
    (the front moved away), the twin rule alone keeps the segment open."""
    from viewer.bake.bounce import face_charts
    from viewer.bake.raytrace import OcclusionTracer, segments_blocked

    bend = np.radians(20.0)
    far = np.array([-np.cos(bend), 0.0, -np.sin(bend)])  # the left facet falls toward x < 0
    up_left = np.array([-np.sin(bend), 0.0, np.cos(bend)])
    floor = quad_triangles([(0, -1, 0), (3, -1, 0), (3, 1, 0), (0, 1, 0)])
    left = quad_triangles([(far[0], -1, far[2]), (0, -1, 0), (0, 1, 0), (far[0], 1, far[2])])
    front = np.concatenate([floor, left])  # (4, 3, 3), facing up
    assert np.cross(front[2, 1] - front[2, 0], front[2, 2] - front[2, 0]) @ up_left > 0
    back = front[:, [0, 2, 1]]
    wall = quad_triangles([(2, -1, 0), (2, 1, 0), (2, 1, 1), (2, -1, 1)])
    chart = np.array([0] * 4 + [1] * 4 + [2] * 2)
    twin = np.array([4, 5, 6, 7, 0, 1, 2, 3, -1, -1])
    a = np.array([[0.5, 0, 0.001], [1.5, 0, 0.001]], dtype=np.float32)
    b = np.array([0.5 * far + 0.001 * up_left, [2.5, 0, 0.001]], dtype=np.float32)
    assert 0.5 * (a[0, 2] + b[0, 2]) < -0.05  # the chord dips under the ridge
    own = np.zeros(2, dtype=np.int64)
    tracer = OcclusionTracer(np.concatenate([front, back, wall]).astype(np.float32))
    assert segments_blocked(tracer, a, b, own, face_charts(chart, twin)).tolist() == [False, True]
    away = front + np.array([0.0, 0.0, -100.0])
    tracer = OcclusionTracer(np.concatenate([away, back, wall]).astype(np.float32))
    assert segments_blocked(tracer, a, b, own, face_charts(chart, twin)).tolist() == [False, True]
    assert segments_blocked(tracer, a, b, own, face_charts(chart, None)).tolist() == [True, True]


def test_leak_room_bake_on_helper_processes_is_the_same(monkeypatch):
    """The straddling texels' tables travel to the tracing processes in shared memory: a bounce bake
    traced there is byte for byte the one traced in this process (and the tables change it)."""
    import viewer.bake as bake_module
    from viewer.bake import bounce
    from viewer.bake.parallel import TracePool
    from viewer.scene.builtin import scene_from_objects

    scene = scene_from_objects("leak-room", leak_room_objects(0.03), source="test:leak-room")
    alone = _bake(scene, BOUNCES, samples=4)
    workers = []

    class Counted(TracePool):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            workers.append(self.workers)

    monkeypatch.setattr(bake_module, "TracePool", Counted)
    monkeypatch.setattr(bake_module, "POOL_MIN_RAYS", 0)
    monkeypatch.setattr(bake_module, "cores", lambda: 2)
    pooled = _bake(scene, BOUNCES, samples=4)
    assert workers == [2]
    assert np.array_equal(alone.arrays["samples"], pooled.arrays["samples"])
    real = bounce.resolve_tables

    def none_straddling(links, *args):  # the hits as before, the denoise as it is
        import dataclasses

        return real(dataclasses.replace(links, straddle=np.zeros_like(links.straddle)), *args)

    monkeypatch.setattr(bounce, "resolve_tables", none_straddling)
    assert not np.array_equal(_bake(scene, BOUNCES, samples=4).arrays["samples"], pooled.arrays["samples"])
