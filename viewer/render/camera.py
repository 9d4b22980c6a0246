"""Orbit camera and the matrices of the views (numpy, column-vector convention).

Matrices are 4x4 float64 with points as columns (p' = M @ p); ``gl_bytes`` gives the
column-major float32 bytes OpenGL expects.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from viewer import constants

MOVE_STEP_M = 0.5  # W/A/S/D step of the built-in scenes' view, metres
FRAME_QUANTILE = 0.01  # the share of the geometry's weight each side of the framed box may leave out
FRAME_AREA_CAP = 100.0  # a triangle larger than this many median triangles is no part of the framed geometry
FRAME_MARGIN = 0.05  # the geometry's box grows by this fraction of its size on each side
FRAME_OUTLIER_RATIO = 3.0  # the whole bounding box is framed unless its diagonal is this many times the geometry's


def gl_bytes(matrix: np.ndarray) -> bytes:
    return np.ascontiguousarray(matrix.T, dtype="f4").tobytes()


def look_at(eye, target, up) -> np.ndarray:
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    f = target - eye
    f /= np.linalg.norm(f)
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def perspective(fov_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    f = 1.0 / np.tan(np.deg2rad(fov_deg) / 2.0)
    m = np.zeros((4, 4))
    m[0, 0], m[1, 1] = f / aspect, f
    m[2, 2] = (far + near) / (near - far)
    m[2, 3] = 2.0 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def orthographic(left, right, bottom, top, near, far) -> np.ndarray:
    m = np.eye(4)
    m[0, 0] = 2.0 / (right - left)
    m[1, 1] = 2.0 / (top - bottom)
    m[2, 2] = -2.0 / (far - near)
    m[:3, 3] = [-(right + left) / (right - left), -(top + bottom) / (top - bottom), -(far + near) / (far - near)]
    return m


def sun_view_proj(toward_sun: np.ndarray, bounds: np.ndarray, margin: float = 0.02) -> tuple[np.ndarray, float]:
    """Orthographic view from the sun, fitted tightly around the scene's bounding box.

    Returns (matrix, depth range in metres): one unit of [0, 1] depth is that many metres.
    """
    d = np.asarray(toward_sun, dtype=np.float64)
    d /= np.linalg.norm(d)
    centre = bounds.mean(axis=0)
    radius = np.linalg.norm(bounds[1] - bounds[0]) / 2.0
    up = (0.0, 0.0, 1.0) if abs(d[2]) < 0.99 else (0.0, 1.0, 0.0)
    view = look_at(centre + d * radius * 2.0, centre, up)
    corners = np.array([[x, y, z, 1.0] for x in bounds[:, 0] for y in bounds[:, 1] for z in bounds[:, 2]])
    p = (view @ corners.T).T[:, :3]
    lo, hi = p.min(axis=0), p.max(axis=0)
    pad = (hi - lo) * margin
    lo, hi = lo - pad, hi + pad
    return orthographic(lo[0], hi[0], lo[1], hi[1], -hi[2], -lo[2]) @ view, float(hi[2] - lo[2])


@dataclass
class OrbitCamera:
    """Orbits ``target`` at ``distance``; yaw about +z, pitch above the horizon (degrees).

    ``radius`` (metres) is the scene's bounding radius when the camera was framed from a scene's
    bounds (camera_for_scene): the clip planes, the zoom range and the W/A/S/D step then follow
    the scene's size and the distance. Without it (the built-in scenes' view) they are the fixed
    NEAR_M / FAR_M, 0.5 .. 150 m and MOVE_STEP_M of a 10 m room.
    """

    target: tuple = (0.0, 0.0, 0.8)
    distance: float = 16.0  # metres
    yaw_deg: float = -110.0  # from the south-south-west: both walls, the cube and its shadow in view
    pitch_deg: float = 38.0
    fov_deg: float = constants.FOV_DEG
    radius: float | None = None  # metres; see the class docstring
    extent: float | None = None  # metres: the whole scene's bounding radius where it exceeds ``radius``

    def clip_planes(self) -> tuple[float, float]:
        """(near, far) in metres."""
        if self.radius is None:
            return constants.NEAR_M, constants.FAR_M
        far = self.distance + 2.0 * max(self.radius, self.extent or 0.0)
        near = max(0.01 * self.distance, 1e-4 * self.radius)  # far / near stays below ~4e3 at every zoom
        return near, far

    @property
    def move_step(self) -> float:
        """Metres a W/A/S/D press moves the orbit's centre."""
        return MOVE_STEP_M if self.radius is None else self.radius / 15.0

    def eye(self) -> np.ndarray:
        yaw, pitch = np.deg2rad(self.yaw_deg), np.deg2rad(self.pitch_deg)
        offset = np.array([np.cos(pitch) * np.cos(yaw), np.cos(pitch) * np.sin(yaw), np.sin(pitch)])
        return np.asarray(self.target, dtype=np.float64) + self.distance * offset

    def view_proj(self, aspect: float) -> np.ndarray:
        up = (0.0, 0.0, 1.0) if abs(self.pitch_deg) < 89.9 else (0.0, 1.0, 0.0)
        near, far = self.clip_planes()
        return perspective(self.fov_deg, aspect, near, far) @ look_at(self.eye(), self.target, up)

    # interaction -------------------------------------------------------------------
    def rotate(self, dx_px: float, dy_px: float, deg_per_px: float = 0.3) -> None:
        self.yaw_deg -= dx_px * deg_per_px
        # below the pole, where z stays "up" and yaw keeps turning the view
        self.pitch_deg = float(np.clip(self.pitch_deg + dy_px * deg_per_px, -5.0, 89.0))

    def zoom(self, steps: float) -> None:
        lo, hi = (0.5, 150.0) if self.radius is None else (0.01 * self.radius, 10.0 * self.radius)
        self.distance = float(np.clip(self.distance * 0.9 ** steps, lo, hi))

    def move(self, forward: float, right: float) -> None:
        """Move the target in the ground plane, relative to the view (metres)."""
        yaw = np.deg2rad(self.yaw_deg)
        fwd = -np.array([np.cos(yaw), np.sin(yaw), 0.0])
        side = np.array([-fwd[1], fwd[0], 0.0]) * -1.0
        t = np.asarray(self.target, dtype=np.float64) + fwd * forward + side * right
        self.target = tuple(t)


def _weighted_quantile(values: np.ndarray, weights: np.ndarray, q: float) -> float:
    order = np.argsort(values, kind="stable")
    cumulative = np.cumsum(weights[order])
    return float(values[order][min(np.searchsorted(cumulative, q * cumulative[-1]), len(values) - 1)])


def geometry_bounds(scene) -> np.ndarray:
    """(2, 3) float64 min and max corner of where a scene's geometry is: its bounding box, or, where
    a few huge triangles (a ground plane far larger than the level, a skybox) or a few stray ones
    make the box ``FRAME_OUTLIER_RATIO`` times larger than the rest, the box of the rest.

    The rest: the triangles no larger than ``FRAME_AREA_CAP`` median triangles; on each axis, the
    ``FRAME_QUANTILE`` .. 1 - ``FRAME_QUANTILE`` range of their corners weighted by area, grown by
    ``FRAME_MARGIN`` on each side and kept inside the bounding box."""
    full = scene.bounds
    area = scene.face_areas
    if len(area) < 2 or not (area > 0).any():
        return full
    rest = area <= FRAME_AREA_CAP * float(np.median(area[area > 0]))
    if not (area[rest] > 0).any():
        return full
    corners = scene.triangles[rest].reshape(-1, 3)
    w = np.repeat(area[rest] / 3.0, 3)
    lo = np.array([_weighted_quantile(corners[:, k], w, FRAME_QUANTILE) for k in range(3)])
    hi = np.array([_weighted_quantile(corners[:, k], w, 1.0 - FRAME_QUANTILE) for k in range(3)])
    size = hi - lo
    lo, hi = np.maximum(lo - FRAME_MARGIN * size, full[0]), np.minimum(hi + FRAME_MARGIN * size, full[1])
    if np.linalg.norm(full[1] - full[0]) <= FRAME_OUTLIER_RATIO * np.linalg.norm(hi - lo):
        return full
    return np.stack([lo, hi])


def camera_for_scene(scene, fov_deg: float = constants.FOV_DEG, aspect: float | None = None) -> OrbitCamera:
    """The opening view of a scene: its own (the built-in scenes), or framed from where its geometry
    is (:func:`geometry_bounds`: the bounding box, less far outliers such as a huge ground plane):
    the orbit's centre at the middle of that box, looking from the built-in view's direction
    (south-south-west, 38 degrees down), as close as it can be with all eight corners of the box
    inside the view (``aspect`` width / height; default the window's). The far clip plane still
    reaches the whole scene."""
    view = getattr(scene, "view", None)
    if view is not None:
        return OrbitCamera(target=tuple(view.target), distance=view.distance, yaw_deg=view.yaw_deg,
                           pitch_deg=view.pitch_deg, fov_deg=fov_deg)
    aspect = aspect or constants.WINDOW_SIZE[0] / constants.WINDOW_SIZE[1]
    full = scene.bounds
    b = geometry_bounds(scene)
    radius = max(float(np.linalg.norm(b[1] - b[0])) / 2.0, 1e-3)
    extent = float(np.linalg.norm(full[1] - full[0])) / 2.0
    camera = OrbitCamera(target=tuple(float(v) for v in b.mean(axis=0)), fov_deg=fov_deg, radius=radius,
                         extent=extent if extent > radius else None)
    corners = np.array([[x, y, z, 1.0] for x in b[:, 0] for y in b[:, 1] for z in b[:, 2]])

    def fits(distance: float) -> bool:
        camera.distance = distance
        clip = corners @ camera.view_proj(aspect).T
        if (clip[:, 3] <= 0).any():
            return False
        ndc = clip[:, :2] / clip[:, 3:]
        return bool((np.abs(ndc) <= 0.95).all())

    lo, hi = 0.0, radius / np.sin(np.deg2rad(fov_deg) / 2.0) / min(1.0, aspect)  # the bounding sphere fits at hi
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if fits(mid) else (mid, hi)
    camera.distance = float(hi)
    return camera


def top_down_camera(centre=(0.0, 0.0, 0.0), height: float = 14.0, fov_deg: float = 50.0) -> OrbitCamera:
    """Looking straight down at ``centre`` from ``height`` metres (tests, comparisons)."""
    return OrbitCamera(target=tuple(centre), distance=height, yaw_deg=-90.0, pitch_deg=89.95, fov_deg=fov_deg)
