"""Small vector helpers shared by the binder and the blink repair (numpy only)."""
from __future__ import annotations

import numpy as np


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.cross`` over the last axis, written out (several times faster on large batches)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def cross_rows(a, b) -> np.ndarray:
    """The cross product of component-major vectors ``[3, ...]`` (each row one component)."""
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def dot_rows(a, b) -> np.ndarray:
    """The dot product of component-major vectors ``[3, ...]``."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
