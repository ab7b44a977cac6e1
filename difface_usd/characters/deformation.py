"""Deformation transfer (Sumner & Popovic 2004) from the template onto the fitted template.

Each skin triangle's deformation gradient on the template (its local frame: two edges and the
scaled normal, deformed against rest) is applied to the same triangle of the fitted template,
and the fitted vertices are solved from those gradients by sparse least squares (one factorised
Poisson system, many frames). So a rotating jaw turns the character's longer jaw about the same
hinge instead of sliding it by the template's displacement; where the two shapes agree the result
is the template's own displacement.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.linalg import splu

GAUGE = 1e-4       # weak pull toward the plain displacement: fixes translation and the slowest modes


def _frames(points: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """[..., T, 3, 3] columns: edge b-a, edge c-a, normal scaled by 1/sqrt(|normal|)."""
    a, b, c = points[..., faces[:, 0], :], points[..., faces[:, 1], :], points[..., faces[:, 2], :]
    e1, e2 = b - a, c - a
    n = np.cross(e1, e2)
    n = n / np.sqrt(np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-20))
    return np.stack([e1, e2, n], axis=-1)


class GradientTransfer:
    """``motion(d)``: how the fitted template moves for template displacements ``d`` [F, Vt, 3]."""

    def __init__(self, template: np.ndarray, fitted: np.ndarray, faces: np.ndarray):
        self.template, self.fitted = np.asarray(template, np.float64), np.asarray(fitted, np.float64)
        self.vertices = np.unique(faces)
        local = np.searchsorted(self.vertices, faces)
        self.faces, self.local = faces, local
        n, t = len(self.vertices), len(faces)
        self.rest_frames = _frames(self.template, faces)                                # [T, 3, 3]
        self.rest_inverse = np.linalg.inv(self.rest_frames)
        self.fitted_edges = _frames(self.fitted, faces)[..., :2]                        # [T, 3, 2]
        rows = np.repeat(np.arange(2 * t), 2)
        cols = np.stack([local[:, 1], local[:, 0], local[:, 2], local[:, 0]], axis=1).ravel()
        vals = np.tile([1.0, -1.0], 2 * t)
        self.edges = sp.csr_matrix((vals, (rows, cols)), shape=(2 * t, n))
        self.solver = splu((self.edges.T @ self.edges + GAUGE * sp.identity(n)).tocsc())

    def motion(self, d: np.ndarray) -> np.ndarray:
        """Motion [F, Vt, 3] of the fitted template for template displacements ``d`` [F, Vt, 3]
        (exactly zero where ``d`` is: the gradient change ``(V' - V) V^-1`` is built, not ``V' V^-1 - I``)."""
        d = np.asarray(d, np.float64)
        change = (_frames(self.template + d, self.faces) - self.rest_frames) @ self.rest_inverse   # [F, T, 3, 3]
        wanted = change @ self.fitted_edges                                             # [F, T, 3, 2] edge motion
        f = len(d)
        rows = wanted.transpose(1, 3, 0, 2).reshape(2 * len(self.faces), f * 3)       # edge rows x (frame, xyz)
        plain = d[:, self.vertices].transpose(1, 0, 2).reshape(len(self.vertices), f * 3)
        solved = self.solver.solve(self.edges.T @ rows + GAUGE * plain)
        out = d.copy()
        out[:, self.vertices] = solved.reshape(len(self.vertices), f, 3).transpose(1, 0, 2)
        return out
