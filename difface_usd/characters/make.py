"""Test characters made from the shipped default head, reproducibly (same call, same arrays).

- ``remeshed``: the head's skin decimated and subdivided by VTK (pyvista): another vertex count and order.
- ``stylised``: other proportions (wider mouth, bigger eyes, longer jaw), 10x the size, Z-up and
  facing -Y, the vertex order shuffled; it keeps the head's eyeballs, teeth and tongue as separate
  parts and gets a neck-and-shoulder piece, so it also carries geometry the template does not cover.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from difface_usd.assets import HeadAsset, default_head

SEED = 9


@dataclass(frozen=True, eq=False)
class Character:
    name: str
    points: np.ndarray          # [V, 3] float32 in the character's own units and axes
    faces: np.ndarray           # [F, 3] int32
    up_axis: str                # "Y" or "Z"
    meters_per_unit: float


def _polydata(points: np.ndarray, faces: np.ndarray):
    import pyvista as pv

    cells = np.hstack([np.full((len(faces), 1), 3), faces]).astype(np.int64).ravel()
    return pv.PolyData(np.asarray(points, np.float64), cells)


def _triangles(poly) -> tuple[np.ndarray, np.ndarray]:
    poly = poly.triangulate().clean()
    return np.asarray(poly.points, np.float32), poly.faces.reshape(-1, 4)[:, 1:].astype(np.int32)


def _skin(head: HeadAsset) -> tuple[np.ndarray, np.ndarray]:
    keep = np.zeros(len(head.points), bool)
    keep[head.regions["skin"]] = True
    faces = head.faces[keep[head.faces].all(axis=1)]
    remap = np.cumsum(keep) - 1
    return head.points[keep], remap[faces]


def remeshed(*, reduction: float = 0.5, subdivide: int = 1, head: HeadAsset | None = None) -> Character:
    """The skin decimated by ``reduction`` then ``subdivide`` rounds of linear subdivision."""
    points, faces = _skin(head or default_head())
    poly = _polydata(points, faces).decimate_pro(reduction, preserve_topology=True)
    if subdivide:
        poly = poly.subdivide(subdivide, subfilter="linear")
    pts, tris = _triangles(poly)
    return Character(f"remeshed_{len(pts)}", pts, tris, "Y", 1.0)


def _bump(points: np.ndarray, centre: np.ndarray, sigma: float) -> np.ndarray:
    return np.exp(-((points - centre) ** 2).sum(axis=1) / (2 * sigma ** 2))


def _stylise(head: HeadAsset) -> np.ndarray:
    p = np.asarray(head.points, np.float64).copy()
    mouth = p[head.regions["lips"]].mean(axis=0)
    p[:, 0] += 0.3 * (p[:, 0] - mouth[0]) * _bump(p, mouth, 0.025)                 # wider mouth
    for eye in ("eye_left", "eye_right"):
        centre = p[head.regions[eye]].mean(axis=0)
        p += 0.3 * (p - centre) * _bump(p, centre, 0.018)[:, None]                 # bigger eyes
    below = np.clip((mouth[1] - p[:, 1]) / 0.04, 0.0, 1.0)
    p[:, 1] -= 0.015 * below * np.clip((p[:, 2] - mouth[2] + 0.12) / 0.06, 0.0, 1.0)  # longer jaw, front only
    return p


def _shoulders(head: HeadAsset) -> tuple[np.ndarray, np.ndarray]:
    """A closed neck-and-shoulder piece under the head's neck cut (a separate part)."""
    import pyvista as pv

    p = head.points
    neck_y = float(p[head.regions["skin"], 1].min())
    body = pv.ParametricEllipsoid(0.2, 0.06, 0.12, u_res=24, v_res=12, w_res=12)
    body.translate((0.0, neck_y - 0.07, float(p[head.regions["skin"], 2].mean())), inplace=True)
    return _triangles(body)


def stylised(*, head: HeadAsset | None = None, scale: float = 10.0) -> Character:
    head = head or default_head()
    parts = [(_stylise(head), np.asarray(head.faces)), _shoulders(head)]
    points = np.concatenate([pts for pts, _ in parts])
    offsets = np.cumsum([0] + [len(pts) for pts, _ in parts[:-1]])
    faces = np.concatenate([f + o for (_, f), o in zip(parts, offsets)])
    order = np.random.default_rng(SEED).permutation(len(points))      # new index of old vertex i: rank
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    points, faces = points[order], rank[faces]
    z_up = np.stack([points[:, 0], -points[:, 2], points[:, 1]], axis=1)  # Y-up +Z forward -> Z-up -Y forward
    return Character(f"stylised_{len(points)}", (z_up * scale).astype(np.float32), faces.astype(np.int32),
                     "Z", 1.0 / scale)     # 10 units to the metre: a head-sized head in decimetres


KINDS = {"remeshed": remeshed, "stylised": stylised}
