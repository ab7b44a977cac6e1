"""The one camera model both backends draw with: a pinhole looking down -Z (USD/GL convention).

`ViewCamera` is plain numpy so it pickles into worker processes; it is built either from a
`UsdGeom.Camera` (see `scene.usd_camera`) or by `frame_bounds`, the automatic framing.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ViewCamera:
    camera_to_world: np.ndarray  # [4, 4] float64, row-vector convention (p_world = [p, 1] @ M)
    fov_y: float                 # vertical field of view, degrees, already fitted to the image
    near: float
    far: float
    name: str = "auto"           # prim path of the USD camera, or "auto"

    @property
    def world_to_camera(self) -> np.ndarray:
        return np.linalg.inv(self.camera_to_world)

    @property
    def eye(self) -> np.ndarray:
        return self.camera_to_world[3, :3].copy()

    @property
    def forward(self) -> np.ndarray:
        return -self.camera_to_world[2, :3] / np.linalg.norm(self.camera_to_world[2, :3])

    @property
    def up(self) -> np.ndarray:
        return self.camera_to_world[1, :3] / np.linalg.norm(self.camera_to_world[1, :3])

    def to_view(self, points_world: np.ndarray) -> np.ndarray:
        """World points [N, 3] -> camera space [N, 3] (the eye at the origin, looking down -Z)."""
        m = self.world_to_camera
        return points_world @ m[:3, :3] + m[3, :3]

    def to_pixels(self, points_view: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
        """Camera-space points -> (pixel xy [N, 2] with row 0 at the top, depth [N] > 0 in front)."""
        depth = -points_view[:, 2]
        focal = 1.0 / math.tan(math.radians(self.fov_y) / 2.0)
        aspect = width / height
        with np.errstate(divide="ignore", invalid="ignore"):
            x_ndc = (focal / aspect) * points_view[:, 0] / depth
            y_ndc = focal * points_view[:, 1] / depth
        xy = np.stack([(x_ndc + 1.0) * 0.5 * width, (1.0 - y_ndc) * 0.5 * height], axis=1)
        return xy, depth


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Camera-to-world matrix (row-vector convention) of a camera at `eye` looking at `target`."""
    back = eye - target
    back = back / np.linalg.norm(back)
    right = np.cross(up, back)
    right = right / np.linalg.norm(right)
    true_up = np.cross(back, right)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3], m[3, :3] = right, true_up, back, eye
    return m


def fitted_fov_y(tan_half_h: float, tan_half_v: float, aspect: float) -> float:
    """Vertical FOV for an image of `aspect` that shows the whole aperture (the window expands)."""
    tan_v = max(tan_half_v, tan_half_h / aspect)
    return math.degrees(2.0 * math.atan(tan_v))


def frame_bounds(lo: np.ndarray, hi: np.ndarray, aspect: float, *, up_axis: str = "Y",
                 fov_y: float = 30.0, yaw_deg: float = 20.0, pitch_deg: float = 8.0,
                 margin: float = 0.95) -> ViewCamera:
    """Automatic framing: a front view of the box [lo, hi] turned a little to 3/4 and looking
    slightly down, at the distance where the eight corners of the box fit the frame scaled by
    `margin` (below 1: a head is rounder than its box, its corners are empty space).

    "Front" is +Z for a Y-up stage and -Y for a Z-up stage (the usual facing of a character)."""
    lo, hi = np.asarray(lo, np.float64), np.asarray(hi, np.float64)
    center = (lo + hi) / 2.0
    if up_axis == "Z":
        up, front, side = np.array([0.0, 0, 1]), np.array([0.0, -1, 0]), np.array([1.0, 0, 0])
    else:
        up, front, side = np.array([0.0, 1, 0]), np.array([0.0, 0, 1]), np.array([1.0, 0, 0])
    yaw, pitch = math.radians(yaw_deg), math.radians(pitch_deg)
    direction = math.cos(pitch) * (math.cos(yaw) * front + math.sin(yaw) * side) + math.sin(pitch) * up
    basis = look_at(center + direction, center, up)[:3, :3]          # rows: right, up, back
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    local = (corners - center) @ basis.T                              # corner coords along right/up/back
    tan_v = math.tan(math.radians(fov_y) / 2.0)
    tan_h = tan_v * aspect
    # A corner at (x, y, b) fits when |x| <= (d - b) tan_h / margin, same for y with tan_v.
    distance = float(np.max(local[:, 2] + margin * np.maximum(np.abs(local[:, 0]) / tan_h,
                                                               np.abs(local[:, 1]) / tan_v)))
    extent = float(np.linalg.norm(hi - lo)) + 1e-6
    eye = center + direction * distance
    return ViewCamera(look_at(eye, center, up), fov_y, near=max(distance - extent, distance * 0.05),
                      far=distance + extent, name="auto")
