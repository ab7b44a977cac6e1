"""Does a mesh number its vertices the way a face model's template does?

The face model predicts a displacement per vertex *index*. A mesh with the right vertex count in
another order would get well-formed nonsense, so the count alone is not enough. Vertices that are
neighbours on the template stay close on any head in the same order (another identity, another
scale or placement) and scatter across the head when the order differs. ``neighbour_stretch``
compares the two, scale-free; numpy and scipy only, so both sides of the package may use it.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

NEIGHBOURS = 4
MAX_STRETCH = 4.0   # same order: about 1 (1-2 for other identities); shuffled: about 20 on the default head


def _relative_spread(points: np.ndarray, i: np.ndarray, j: np.ndarray) -> float:
    diagonal = float(np.linalg.norm(points.max(axis=0) - points.min(axis=0)))
    if not np.isfinite(diagonal) or diagonal == 0.0:
        return float("inf")
    return float(np.median(np.linalg.norm(points[i] - points[j], axis=1))) / diagonal


def neighbour_stretch(template: np.ndarray, points: np.ndarray) -> float:
    """How much farther apart the template's nearest-neighbour pairs lie on ``points`` than on the
    template, each relative to its own bounding-box diagonal (1 = the same vertex order)."""
    template = np.asarray(template, dtype=np.float64)
    points = np.asarray(points, dtype=np.float64)
    if template.shape != points.shape:
        raise ValueError(f"template {template.shape} and points {points.shape} differ")
    k = min(NEIGHBOURS, len(template) - 1)
    if k < 1:
        return 1.0
    _, idx = cKDTree(template).query(template, k=k + 1)
    i = np.repeat(np.arange(len(template)), k)
    j = idx[:, 1:].ravel()
    return _relative_spread(points, i, j) / _relative_spread(template, i, j)


def same_order(template: np.ndarray, points: np.ndarray) -> bool:
    """``points`` has the template's vertex count and numbers its vertices the same way."""
    template, points = np.asarray(template), np.asarray(points)
    return template.shape == points.shape and neighbour_stretch(template, points) <= MAX_STRETCH
