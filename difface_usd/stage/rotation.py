"""Head rotation conversions (numpy): the engine speaks axis-angle, USD's orient op speaks quaternions.

Quaternions here are ``[..., 4]`` arrays ordered (w, x, y, z), the order of ``Gf.Quatf(real, imaginary)``.
"""
from __future__ import annotations

import numpy as np


def axis_angle_to_quat(rotvec: np.ndarray) -> np.ndarray:
    rotvec = np.asarray(rotvec, dtype=np.float64)
    angle = np.linalg.norm(rotvec, axis=-1, keepdims=True)
    half = 0.5 * angle
    # sin(half)/angle -> 0.5 as angle -> 0; the series keeps tiny rotations exact.
    small = angle < 1e-8
    scale = np.where(small, 0.5 - angle**2 / 48.0, np.sin(half) / np.where(small, 1.0, angle))
    return np.concatenate([np.cos(half), rotvec * scale], axis=-1)


def quat_to_axis_angle(quat: np.ndarray) -> np.ndarray:
    q = np.asarray(quat, dtype=np.float64)
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where(q[..., :1] < 0, -q, q)            # shortest rotation: w >= 0
    sin_half = np.linalg.norm(q[..., 1:], axis=-1, keepdims=True)
    angle = 2.0 * np.arctan2(sin_half, q[..., :1])
    small = sin_half < 1e-8
    scale = np.where(small, 2.0, angle / np.where(small, 1.0, sin_half))
    return q[..., 1:] * scale


def nlerp(q0: np.ndarray, q1: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """Normalised linear interpolation along the shorter arc (close to slerp between video frames)."""
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    q1 = np.where(np.sum(q0 * q1, axis=-1, keepdims=True) < 0, -q1, q1)
    w = np.asarray(weight, dtype=np.float64)[..., None]
    q = (1.0 - w) * q0 + w * q1
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def nearest_rotation(linear: np.ndarray) -> np.ndarray:
    """[3, 3] the orthogonal matrix nearest ``linear`` (scale and shear removed; det -1 for a mirror)."""
    u, _, vt = np.linalg.svd(np.asarray(linear, dtype=np.float64))
    return u @ vt


def model_to_head_axes(mesh_to_head: np.ndarray, mesh_to_model: np.ndarray) -> np.ndarray:
    """[3, 3] the turn from the model's axes (x nod, y turn, z tilt; Y up, +Z forward) into a head
    prim's: a Z-up character's turn is about its own Z. ``mesh_to_head``: the linear part of the
    mesh-to-head transform, USD row vectors (``p @ M``; scale and shear are removed);
    ``mesh_to_model``: the mesh's axes in the model's (column vectors; a binding's rotation, or
    identity for the model's own topology). Its transpose turns the head's axes into the model's."""
    return nearest_rotation(np.asarray(mesh_to_head, np.float64).T) @ np.asarray(mesh_to_model, np.float64).T


def in_axes(rotvec: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """Rotation vectors ``[..., 3]`` re-expressed in other axes: ``axes`` [3, 3] (orthogonal, column
    vectors) maps the vectors' frame into the new one. A rotation vector is a pseudovector, so a
    mirror (det -1) also flips its sign: the rotation stays proper (``R' = A R A^T``)."""
    axes = np.asarray(axes, dtype=np.float64)
    return np.linalg.det(axes) * (np.asarray(rotvec, dtype=np.float64) @ axes.T)


def matrix_to_axis_angle(matrix: np.ndarray) -> np.ndarray:
    """``[..., 3, 3]`` rotations (column vectors) -> axis-angle ``[..., 3]``."""
    from scipy.spatial.transform import Rotation

    m = np.asarray(matrix, dtype=np.float64)
    return Rotation.from_matrix(m.reshape(-1, 3, 3)).as_rotvec().reshape(*m.shape[:-2], 3)
