"""Regions of a bound character (lips, jaw, eyelids, face, eyes, lip midlines), derived through its
binding so masks, edits, previews and metrics work on its own vertex ids."""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from difface_usd.characters.template import Template

SKIN_REGIONS = ("face", "lips", "jaw", "eyelids")
MIDLINE_VERTICES = 3
EYE_REACH = 0.02            # m: a separate part whose centre lies this close to a template eye is that eye


def component_labels(triangles: np.ndarray, n: int) -> np.ndarray:
    edges = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]]])
    graph = sp.coo_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def main_component_mask(triangles: np.ndarray, n: int, near: np.ndarray) -> np.ndarray:
    """Vertices of the connected part holding most of the ``near`` vertices (the skin). Other parts
    (eyeballs, teeth, a separate body) stay at rest: the template cannot tell how they move."""
    labels = component_labels(triangles, n)
    counts = np.bincount(labels[near], minlength=labels.max() + 1)
    return labels == int(np.argmax(counts))


def derive_regions(template: Template, fitted: np.ndarray, points: np.ndarray, *, triangles: np.ndarray,
                   barycentrics: np.ndarray, weights: np.ndarray, components: np.ndarray) -> dict[str, np.ndarray]:
    """Character vertex ids per region, from where each vertex is bound on the template.

    ``points`` are the character's rest points in template space, ``components`` its main part.
    """
    u, v = barycentrics[:, 0], barycentrics[:, 1]
    corner_weights = np.stack([1 - u - v, u, v], axis=1)
    corners = template.faces[triangles]
    moving = weights > 0.5
    out = {}
    for name in SKIN_REGIONS:
        member = np.zeros(template.n_vertices)
        member[template.regions[name]] = 1.0
        out[name] = np.flatnonzero(moving & ((member[corners] * corner_weights).sum(axis=1) > 0.5))
    jaw = np.zeros(len(points), bool)
    jaw[out["jaw"]] = True
    lips = out["lips"]
    for name, side in (("lip_upper_mid", ~jaw[lips]), ("lip_lower_mid", jaw[lips])):
        candidates = lips[side]
        centre = fitted[template.regions[name]].mean(axis=0)
        k = min(MIDLINE_VERTICES, len(candidates))
        out[name] = np.sort(candidates[np.argsort(np.linalg.norm(points[candidates] - centre, axis=1))[:k]])
    out.update(_eyes(template, fitted, points, ~components))
    return {k: v.astype(np.int64) for k, v in out.items()}


def _eyes(template: Template, fitted: np.ndarray, points: np.ndarray, separate: np.ndarray) -> dict[str, np.ndarray]:
    """Separate parts centred on a fitted template eyeball: the character's eyes."""
    ids = np.flatnonzero(separate)
    out = {"eye_left": np.zeros(0, np.int64), "eye_right": np.zeros(0, np.int64)}
    if len(ids) == 0:
        out["eyes"] = out["eye_left"]
        return out
    centres = {n: fitted[template.regions[n]].mean(axis=0) for n in out}
    tree = cKDTree(np.stack(list(centres.values())))
    dist, which = tree.query(points[ids])
    for i, name in enumerate(out):
        out[name] = ids[(which == i) & (dist < EYE_REACH)]
    out["eyes"] = np.sort(np.concatenate([out["eye_left"], out["eye_right"]]))
    return out
