"""The numpy software rasterizer: the backend that always works (no GL, no torch).

Fully vectorised: every triangle's pixel bounding box is expanded into candidate
(triangle, pixel) pairs, edge functions keep the inside ones, a z-buffer built with
`np.minimum.at` picks the nearest, and only the winning pixels are shaded. Perspective-correct
interpolation; no anti-aliasing (VTK is run without it too, so the two match).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .camera import ViewCamera
from .scene import DrawMesh
from .shading import phong, vertex_normals


@dataclass
class Frame:
    rgba: np.ndarray    # [H, W, 4] float32, linear, premultiplied (alpha 0 on background)
    depth: np.ndarray   # [H, W] float32, camera-space depth along the view axis; +inf on background
    normal: np.ndarray  # [H, W, 3] float32, world-space unit normals; 0 on background

    @property
    def coverage(self) -> np.ndarray:
        return np.isfinite(self.depth)


def merge(meshes: list[DrawMesh]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Concatenate meshes into one (points, triangles, colors)."""
    if not meshes:
        return np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int32), np.zeros((0, 3), np.float32)
    offsets = np.cumsum([0] + [len(m.points) for m in meshes[:-1]])
    points = np.concatenate([m.points for m in meshes])
    triangles = np.concatenate([m.triangles + o for m, o in zip(meshes, offsets)]).astype(np.int32)
    colors = np.concatenate([m.colors for m in meshes])
    return points, triangles, colors


def empty_frame(width: int, height: int) -> Frame:
    return Frame(np.zeros((height, width, 4), np.float32), np.full((height, width), np.inf, np.float32),
                 np.zeros((height, width, 3), np.float32))


class RasterRenderer:
    name = "raster"

    def __init__(self, width: int, height: int):
        self.width, self.height = width, height

    def describe(self) -> str:
        return f"hydra_preview raster (numpy {np.__version__})"

    def render(self, meshes: list[DrawMesh], camera: ViewCamera) -> Frame:
        w, h = self.width, self.height
        frame = empty_frame(w, h)
        points, triangles, colors = merge(meshes)
        if len(triangles) == 0:
            return frame
        normals_world = vertex_normals(points, triangles)
        view = camera.to_view(points.astype(np.float64))
        xy, depth = camera.to_pixels(view, w, h)
        covered = _coverage(triangles, xy, depth, camera=camera, size=(w, h))
        if covered is None:
            return frame
        tris, area, tri_id, px, py, b0, b1, b2 = covered

        # Perspective-correct weights: interpolate 1/z in screen space.
        inv_z = 1.0 / depth[tris]                                          # [T, 3]
        w0, w1, w2 = b0 * inv_z[tri_id, 0], b1 * inv_z[tri_id, 1], b2 * inv_z[tri_id, 2]
        sample_depth = 1.0 / (w0 + w1 + w2)

        # Z-buffer: nearest sample per pixel; ties go to the last candidate (deterministic).
        pixel = py * w + px
        zbuf = np.full(w * h, np.inf)
        np.minimum.at(zbuf, pixel, sample_depth)
        win = sample_depth == zbuf[pixel]
        owner = np.full(w * h, -1, np.int64)
        owner[pixel[win]] = np.nonzero(win)[0]
        hit = np.nonzero(owner >= 0)[0]
        s = owner[hit]
        t = tris[tri_id[s]]
        wts = np.stack([w0[s], w1[s], w2[s]], axis=1) * sample_depth[s, None]   # [M, 3], sum to 1

        def interp(attr):
            return np.einsum("mk,mkc->mc", wts, attr[t])

        n_world = interp(normals_world.astype(np.float64))
        n_world /= np.maximum(np.linalg.norm(n_world, axis=1, keepdims=True), 1e-12)
        albedo = interp(colors.astype(np.float64))
        n_view = n_world @ camera.world_to_camera[:3, :3]
        n_view /= np.maximum(np.linalg.norm(n_view, axis=1, keepdims=True), 1e-12)
        pos_view = interp(view)
        to_eye = -pos_view / np.maximum(np.linalg.norm(pos_view, axis=1, keepdims=True), 1e-12)
        # Two-sided lighting as in VTK: back-facing triangles (clockwise on screen, since our
        # pixel rows run downwards) are lit with the flipped normal.
        back = area[tri_id[s]] > 0
        n_view[back] *= -1.0
        rgb = phong(n_view, to_eye, albedo)

        rgba = frame.rgba.reshape(-1, 4)
        rgba[hit, :3] = rgb
        rgba[hit, 3] = 1.0
        frame.depth.reshape(-1)[hit] = sample_depth[s]
        frame.normal.reshape(-1, 3)[hit] = n_world
        return frame

    def close(self) -> None:
        pass


class Coverage(NamedTuple):
    """The (triangle, pixel) pairs whose pixel centre lies inside a drawn triangle."""

    tris: np.ndarray     # [T, 3] the triangles kept
    area: np.ndarray     # [T] their signed screen area (> 0: clockwise on screen, back-facing)
    tri_id: np.ndarray   # per pair: index into tris
    px: np.ndarray       # per pair: pixel column
    py: np.ndarray       # per pair: pixel row
    b0: np.ndarray       # per pair: screen-space barycentrics
    b1: np.ndarray
    b2: np.ndarray


def _coverage(triangles: np.ndarray, xy: np.ndarray, depth: np.ndarray, *, camera: ViewCamera,
              size: tuple[int, int]) -> Coverage | None:
    """Every covered (triangle, pixel) pair, or None when no triangle covers a pixel centre."""
    w, h = size
    # Keep triangles fully in front of the near plane (no clipping: a preview camera does
    # not cut through the face) and facing either way (two-sided, like VTK).
    tri_depth = depth[triangles]
    keep = np.all(tri_depth > camera.near, axis=1) & np.all(tri_depth < camera.far, axis=1)
    tris = triangles[keep]
    if len(tris) == 0:
        return None
    v0, v1, v2 = (xy[tris[:, k]] for k in range(3))
    area = (v1[:, 0] - v0[:, 0]) * (v2[:, 1] - v0[:, 1]) - (v1[:, 1] - v0[:, 1]) * (v2[:, 0] - v0[:, 0])
    corners = np.stack([v0, v1, v2], axis=1)
    x_lo = np.clip(np.ceil(corners[..., 0].min(1) - 0.5), 0, w).astype(np.int64)
    x_hi = np.clip(np.floor(corners[..., 0].max(1) - 0.5), -1, w - 1).astype(np.int64)
    y_lo = np.clip(np.ceil(corners[..., 1].min(1) - 0.5), 0, h).astype(np.int64)
    y_hi = np.clip(np.floor(corners[..., 1].max(1) - 0.5), -1, h - 1).astype(np.int64)
    bw, bh = x_hi - x_lo + 1, y_hi - y_lo + 1
    live = (bw > 0) & (bh > 0) & (np.abs(area) > 1e-12)
    tris, v0, v1, v2, area = tris[live], v0[live], v1[live], v2[live], area[live]
    x_lo, y_lo, bw, bh = x_lo[live], y_lo[live], bw[live], bh[live]
    if len(tris) == 0:
        return None

    # Barycentrics are affine in the pixel position: b_k = a_k x + b_k y + c_k per triangle,
    # so each candidate costs three gathers per coordinate instead of re-deriving edges.
    inv_area = 1.0 / area
    coef = []
    for p, q in ((v1, v2), (v2, v0)):  # b0 from edge v1->v2, b1 from edge v2->v0
        a_x = -(q[:, 1] - p[:, 1]) * inv_area
        a_y = (q[:, 0] - p[:, 0]) * inv_area
        coef.append((a_x, a_y, -(a_x * p[:, 0] + a_y * p[:, 1])))

    # Candidate (triangle, pixel) pairs.
    count = bw * bh
    tri_id = np.repeat(np.arange(len(tris), dtype=np.int32), count)
    local = np.arange(count.sum(), dtype=np.int64) - np.repeat(np.cumsum(count) - count, count)
    row, col = np.divmod(local, bw[tri_id])
    px = x_lo[tri_id] + col
    py = y_lo[tri_id] + row
    cx, cy = px + 0.5, py + 0.5
    b0 = coef[0][0][tri_id] * cx + coef[0][1][tri_id] * cy + coef[0][2][tri_id]
    b1 = coef[1][0][tri_id] * cx + coef[1][1][tri_id] * cy + coef[1][2][tri_id]
    b2 = 1.0 - b0 - b1
    inside = np.nonzero((b0 >= 0) & (b1 >= 0) & (b2 >= 0))[0]
    tri_id, px, py, b0, b1, b2 = (a[inside] for a in (tri_id, px, py, b0, b1, b2))
    return Coverage(tris=tris, area=area, tri_id=tri_id, px=px, py=py, b0=b0, b1=b1, b2=b2)
