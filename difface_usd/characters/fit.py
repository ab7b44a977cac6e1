"""Non-rigid fit of the template's skin to a character surface, in the template's space.

A few rounds of: closest points on the character (trimesh), rejected when far or facing the other
way, then one sparse least-squares solve for a displacement field that meets them while its graph
Laplacian stays small (a smooth deformation of the template, not a projection: lips, eyelids and
nostrils keep their shape). The stiffness drops each round, so the fit goes from coarse to close.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import trimesh
from scipy.sparse.linalg import splu

from difface_usd.characters.template import Template

# (stiffness, reject correspondences farther than this many metres) per round
SCHEDULE = ((30.0, 0.03), (10.0, 0.02), (3.0, 0.012), (1.0, 0.008), (0.3, 0.006), (0.1, 0.005))
MIN_FACING = 0.3            # cosine between template and character normals for a correspondence
LANDMARK_WEIGHT = 20.0
REVERSE_WEIGHT = 1.0        # weight of the character -> template correspondences (per character sample)
MAX_REVERSE = 20_000        # character points sampled for them


@dataclass(frozen=True, eq=False)
class Fit:
    points: np.ndarray      # [V, 3] the whole template with its skin fitted (other parts follow rigidly)
    distance: np.ndarray    # [V] distance of each fitted vertex to the character surface, metres


def laplacian(n: int, faces: np.ndarray) -> sp.csr_matrix:
    """Uniform graph Laplacian ``I - D^-1 A`` of a triangle mesh with ``n`` vertices."""
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    edges = np.concatenate([edges, edges[:, ::-1]])
    adj = sp.csr_matrix((np.ones(len(edges)), (edges[:, 0], edges[:, 1])), shape=(n, n))
    adj.data[:] = 1.0
    deg = np.asarray(adj.sum(axis=1)).ravel()
    deg[deg == 0] = 1.0
    return (sp.identity(n) - sp.diags(1.0 / deg) @ adj).tocsr()


def _skin_mesh(template: Template) -> tuple[np.ndarray, np.ndarray]:
    """Skin vertex ids and the skin triangles renumbered to them."""
    skin = template.skin
    remap = np.full(template.n_vertices, -1)
    remap[skin] = np.arange(len(skin))
    return skin, remap[template.faces[template.skin_faces]]


def _targets(surface: trimesh.Trimesh, points: np.ndarray, normals: np.ndarray, reach: float, flip: float):
    closest, dist, tri = trimesh.proximity.closest_point(surface, points)
    facing = flip * np.einsum("ij,ij->i", surface.face_normals[tri], normals)
    return closest, dist, (dist < reach) & (facing > MIN_FACING)


def orientation_sign(surface: trimesh.Trimesh, points: np.ndarray, normals: np.ndarray) -> float:
    """+1 when the character's faces wind like the template's (outward), -1 when they are flipped."""
    _, dist, tri = trimesh.proximity.closest_point(surface, points)
    near = dist < np.quantile(dist, 0.5)
    return 1.0 if np.einsum("ij,ij->i", surface.face_normals[tri[near]], normals[near]).sum() >= 0 else -1.0


def fit_template(template: Template, surface: trimesh.Trimesh, *,
                 landmarks: dict[int, np.ndarray] | None = None) -> Fit:
    """Fit the template skin to ``surface`` (the character, already in template space).

    ``landmarks``: template vertex id -> the point it must reach (the character's named vertex).
    """
    skin, faces = _skin_mesh(template)
    rest = template.points[skin]
    lap = laplacian(len(skin), faces)
    smooth = (lap.T @ lap).tocsc()
    anchors = np.zeros(len(skin))
    anchor_at = np.zeros_like(rest)
    if landmarks:
        local = {int(np.searchsorted(skin, v)): p for v, p in landmarks.items()}
        anchors[list(local)] = LANDMARK_WEIGHT
        anchor_at[list(local)] = np.array(list(local.values()))
    current = rest.copy()
    flip = orientation_sign(surface, rest, trimesh.Trimesh(rest, faces, process=False).vertex_normals)
    samples = surface.vertices[::max(1, len(surface.vertices) // MAX_REVERSE)]
    for stiffness, reach in SCHEDULE:
        shape = trimesh.Trimesh(current, faces, process=False)
        closest, _, ok = _targets(surface, current, shape.vertex_normals, reach, flip)
        w = ok.astype(np.float64) + anchors
        pull = np.where(ok[:, None], closest - rest, 0.0) + anchors[:, None] * (anchor_at - rest)
        rows, at = _reverse_rows(shape, samples, reach)
        lhs = sp.diags(w) + REVERSE_WEIGHT * (rows.T @ rows) + stiffness * smooth + 1e-8 * sp.identity(len(skin))
        rhs = pull + REVERSE_WEIGHT * (rows.T @ (at - rows @ rest))
        current = rest + splu(lhs.tocsc()).solve(rhs)
    _, dist, _ = trimesh.proximity.closest_point(surface, current)
    return Fit(_whole(template, skin, current), _spread(template, skin, dist))


def _reverse_rows(shape: trimesh.Trimesh, samples: np.ndarray, reach: float) -> tuple[sp.csr_matrix, np.ndarray]:
    """Character points near the template, each as a row of barycentric weights on the template
    vertices of its closest triangle: the template must cover the character too, not only lie on it
    (without this, a stretched region such as a longer jaw is left partly uncovered)."""
    closest, dist, tri = trimesh.proximity.closest_point(shape, samples)
    near = dist < reach
    bary = trimesh.triangles.points_to_barycentric(shape.triangles[tri[near]], closest[near])
    n = int(near.sum())
    rows = sp.csr_matrix((bary.ravel(), (np.repeat(np.arange(n), 3), shape.faces[tri[near]].ravel())),
                         shape=(n, len(shape.vertices)))
    return rows, samples[near]


def _nearest_skin(template: Template, skin: np.ndarray) -> np.ndarray:
    from scipy.spatial import cKDTree

    _, idx = cKDTree(template.points[skin]).query(template.points)
    return idx


def _whole(template: Template, skin: np.ndarray, fitted_skin: np.ndarray) -> np.ndarray:
    """Every template vertex: skin as fitted, the rest (eyes, teeth, tongue) moved by its nearest skin vertex."""
    near = _nearest_skin(template, skin)
    out = template.points + (fitted_skin - template.points[skin])[near]
    out[skin] = fitted_skin
    return out


def _spread(template: Template, skin: np.ndarray, dist: np.ndarray) -> np.ndarray:
    full = np.zeros(template.n_vertices)
    full[skin] = dist
    return full
