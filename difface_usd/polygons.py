"""USD polygons as triangles, shared by the character binder and the preview renderer (numpy only)."""
from __future__ import annotations

import numpy as np


def fan_triangles(counts: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """USD polygons (faceVertexCounts / faceVertexIndices) as triangles [T, 3], each polygon a fan."""
    counts = np.asarray(counts, dtype=np.int64)
    indices = np.asarray(indices, dtype=np.int64)
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    per_face = np.maximum(counts - 2, 0)
    face = np.repeat(np.arange(len(counts)), per_face)
    j = np.arange(len(face)) - np.repeat(np.cumsum(per_face) - per_face, per_face) + 1
    first = starts[face]
    return np.stack([indices[first], indices[first + j], indices[first + j + 1]], axis=1).astype(np.int64)
