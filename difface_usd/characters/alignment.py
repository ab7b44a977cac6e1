"""Similarity alignment of a character into the template's space (metres, Y up, +Z forward).

Automatic for a head that is roughly upright and faces along an axis: the four orientations a DCC
exports (Y- or Z-up, facing forward or back) are each aligned by trimmed similarity ICP from a
bounding-box start at a few scales, and the best fit wins. Landmarks (named vertex ids) give a
direct Umeyama fit instead, for anything else.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from difface_usd.characters.template import Template
from difface_usd.errors import BindingError

ICP_ITERATIONS = 40
COARSE_ITERATIONS = 15
COARSE_STRIDE = 8           # every 8th template face vertex for trying the starts
TRIM = 0.8                  # keep the closest 80 % of correspondences (extra geometry, uncovered parts)
START_SCALES = 8           # start scales tried per orientation
SCORE_PERCENTILE = 75      # heads score about 2 mm here, spheres, boxes and capsules above 13 mm
TOP_SLICE = 0.35            # the top part of the template height, used to place a start guess
# Character axes -> template axes (rows: template x, y, z in character coordinates), right-handed.
ORIENTATIONS = {
    "y-up, facing +z": np.eye(3),
    "y-up, facing -z": np.diag([-1.0, 1.0, -1.0]),
    "z-up, facing -y": np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]]),
    "z-up, facing +y": np.array([[-1.0, 0, 0], [0, 0, 1.0], [0, 1.0, 0]]),
}


@dataclass(frozen=True, eq=False)
class Similarity:
    """``template = scale * rotation @ character + translation``."""

    scale: float
    rotation: np.ndarray
    translation: np.ndarray

    def apply(self, points: np.ndarray) -> np.ndarray:
        return self.scale * np.asarray(points) @ self.rotation.T + self.translation

    def apply_vector(self, vectors: np.ndarray) -> np.ndarray:
        return self.scale * np.asarray(vectors) @ self.rotation.T

    def invert(self, points: np.ndarray) -> np.ndarray:
        return (np.asarray(points) - self.translation) @ self.rotation / self.scale

    def matrix(self) -> np.ndarray:
        """4x4 in USD's row-vector convention (``p' = p @ M``)."""
        m = np.eye(4)
        m[:3, :3] = (self.scale * self.rotation).T
        m[3, :3] = self.translation
        return m

    @classmethod
    def from_matrix(cls, m: np.ndarray) -> "Similarity":
        linear = np.asarray(m, dtype=np.float64)[:3, :3].T
        scale = float(np.cbrt(np.linalg.det(linear)))
        return cls(scale, linear / scale, np.asarray(m, dtype=np.float64)[3, :3].copy())


def umeyama(src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None) -> Similarity:
    """Least-squares similarity with ``dst ~ scale * R @ src + t`` (Umeyama 1991), no reflection."""
    w = np.ones(len(src)) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    mu_s, mu_d = w @ src, w @ dst
    s0, d0 = src - mu_s, dst - mu_d
    cov = (d0 * w[:, None]).T @ s0
    u, sing, vt = np.linalg.svd(cov)
    fix = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt)) or 1.0])
    rotation = u @ fix @ vt
    var = float(w @ (s0 ** 2).sum(axis=1))
    scale = float(np.trace(np.diag(sing) @ fix) / var) if var > 0 else 1.0
    return Similarity(scale, rotation, mu_d - scale * rotation @ mu_s)


def _top_anchor(points: np.ndarray, height: float) -> np.ndarray:
    """Centre (x, z) of the top ``TOP_SLICE`` of ``points`` at its highest y."""
    top = points[:, 1].max()
    part = points[points[:, 1] > top - TOP_SLICE * height]
    lo, hi = part.min(axis=0), part.max(axis=0)
    return np.array([(lo[0] + hi[0]) / 2, top, (lo[2] + hi[2]) / 2])


def _start_guesses(template: Template, cloud: np.ndarray, rotation: np.ndarray) -> list[Similarity]:
    """Bounding-box starts at scales spanning the per-axis extent ratios (extra geometry such as a
    body widens the character's box along some axes only), crowns and top-slice centres matched."""
    tpl = template.points[template.skin]
    t_ext = tpl.max(axis=0) - tpl.min(axis=0)
    rotated = cloud @ rotation.T
    c_ext = rotated.max(axis=0) - rotated.min(axis=0)
    ratios = [float(t_ext[k] / c_ext[k]) for k in range(3) if c_ext[k] > 0]
    guesses = []
    for scale in np.geomspace(0.8 * min(ratios), 1.6 * max(ratios), START_SCALES) if ratios else [1.0]:
        anchor = _top_anchor(rotated * scale, t_ext[1])
        guesses.append(Similarity(float(scale), rotation, _top_anchor(tpl, t_ext[1]) - anchor))
    return guesses


def _icp(template_points: np.ndarray, tree: cKDTree, start: Similarity, iterations: int) -> tuple[Similarity, float]:
    """Trimmed similarity ICP of the character (``tree`` of its points, own space) onto
    ``template_points``; (fit, 75th-percentile distance in template metres). Nearest neighbours do not change
    under a similarity, so the template is mapped into the character's space and one tree serves all."""
    fit = start
    cloud = tree.data
    for _ in range(iterations):
        dist, idx = tree.query(fit.invert(template_points))
        keep = dist <= np.quantile(dist, TRIM)
        step = umeyama(cloud[idx[keep]], template_points[keep])
        moved = float(np.abs(step.apply(cloud[idx[keep]]) - fit.apply(cloud[idx[keep]])).max())
        fit = step
        if moved < 1e-6:
            break
    dist, _ = tree.query(fit.invert(template_points))
    return fit, float(np.percentile(dist, SCORE_PERCENTILE)) * fit.scale


def auto_align(template: Template, cloud: np.ndarray) -> tuple[Similarity, str, float]:
    """(similarity, orientation name, 75th-percentile distance in template metres) of the best start: every
    start is tried on a sparse sample of the template face, the winner refined on all of it."""
    face = face_skin(template)
    tree = cKDTree(cloud)
    best = None
    for name, rotation in ORIENTATIONS.items():
        for start in _start_guesses(template, cloud, rotation):
            fit, residual = _icp(face[::COARSE_STRIDE], tree, start, COARSE_ITERATIONS)
            if best is None or residual < best[2]:
                best = (fit, name, residual)
    fit, residual = _icp(face, tree, best[0], ICP_ITERATIONS)
    return fit, best[1], residual


def face_skin(template: Template) -> np.ndarray:
    """The template's moving skin (the face region without eyeballs, teeth and tongue)."""
    return template.points[np.intersect1d(template.regions["face"], template.skin)]


def refine(template: Template, cloud: np.ndarray, start: Similarity) -> tuple[Similarity, float]:
    """ICP from a given start (landmarks): their few points leave millimetres to take up."""
    return _icp(face_skin(template), cKDTree(cloud), start, ICP_ITERATIONS)


def landmark_align(template: Template, points: np.ndarray, landmarks: dict[str, int], name: str) -> Similarity:
    """Umeyama fit of named character vertices onto the template's landmarks (three or more)."""
    unknown = sorted(set(landmarks) - set(template.landmarks))
    if unknown:
        raise BindingError(f"{name}: unknown landmark {unknown[0]!r}; known: {', '.join(sorted(template.landmarks))}")
    if len(landmarks) < 3:
        raise BindingError(f"{name}: give at least 3 landmarks, got {len(landmarks)}")
    for key, vid in landmarks.items():
        if not isinstance(vid, (int, np.integer)) or isinstance(vid, bool) or not 0 <= vid < len(points):
            raise BindingError(f"{name}: landmark {key!r} = {vid!r} is not a vertex id in 0..{len(points) - 1}")
    keys = sorted(landmarks)
    src = points[[landmarks[k] for k in keys]]
    dst = template.points[[template.landmarks[k] for k in keys]]
    if np.linalg.matrix_rank(src - src.mean(axis=0), tol=1e-9 * max(1.0, float(np.abs(src).max()))) < 2:
        raise BindingError(f"{name}: the landmarks {', '.join(keys)} lie on one line; pick spread-out points")
    return umeyama(src, dst)
