"""A character mesh as the binder sees it: validated points, triangles, a content hash."""
from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np

from difface_usd.errors import BindingError
from difface_usd.polygons import edges_with_counts, fan_triangles


def mesh_hash(points: np.ndarray, counts: np.ndarray, indices: np.ndarray) -> str:
    """sha256 of the rest points (float32) and the face lists (int32): what a binding is made for."""
    h = hashlib.sha256()
    for array, dtype in ((points, np.float32), (counts, np.int32), (indices, np.int32)):
        a = np.ascontiguousarray(array, dtype=dtype)
        h.update(str(a.shape).encode() + a.tobytes())
    return h.hexdigest()


@dataclass(frozen=True, eq=False)
class CharacterMesh:
    """A checked character mesh: ``points`` [V, 3] in the mesh's own space, ``triangles`` [T, 3]."""

    name: str                  # the prim or file, for messages
    points: np.ndarray
    triangles: np.ndarray
    hash: str

    @classmethod
    def from_polygons(cls, name: str, points, counts, indices) -> "CharacterMesh":
        points = np.asarray(points, dtype=np.float64)
        counts = np.asarray(counts, dtype=np.int64)
        indices = np.asarray(indices, dtype=np.int64)
        if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0 or counts.size == 0:
            raise BindingError(f"{name}: mesh is empty (no points or no faces)")
        if not np.isfinite(points).all():
            bad = int(np.flatnonzero(~np.isfinite(points).all(axis=1))[0])
            raise BindingError(f"{name}: point {bad} is not finite (NaN or infinity)")
        if counts.min() < 3 or int(counts.sum()) != indices.size:
            raise BindingError(f"{name}: faceVertexCounts ({int(counts.sum())} corners, smallest face "
                               f"{int(counts.min())}) do not match the {indices.size} faceVertexIndices")
        if indices.min() < 0 or indices.max() >= len(points):
            raise BindingError(f"{name}: faceVertexIndices reach outside the {len(points)} points")
        triangles = fan_triangles(counts, indices)
        check_manifold(name, triangles)
        return cls(name, points, triangles, mesh_hash(points, counts, indices))

    @property
    def n_vertices(self) -> int:
        return len(self.points)


def check_manifold(name: str, triangles: np.ndarray) -> None:
    """Refuse edges shared by more than two triangles and degenerate triangles (repeated corners)."""
    degenerate = (triangles[:, 0] == triangles[:, 1]) | (triangles[:, 1] == triangles[:, 2]) | \
                 (triangles[:, 0] == triangles[:, 2])
    if degenerate.any():
        raise BindingError(f"{name}: face {int(np.flatnonzero(degenerate)[0])} repeats a vertex; clean the mesh")
    unique, counts = edges_with_counts(triangles)
    if (counts > 2).any():
        a, b = unique[np.argmax(counts)]
        raise BindingError(f"{name}: mesh is non-manifold: the edge between points {a} and {b} is shared by "
                           f"{counts.max()} faces; clean the mesh before binding")
