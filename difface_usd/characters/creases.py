"""The crease blend: character points bound across a fold of the template move with their neighbours.

A character finer than the template can smooth over one of its creases. The 110k remeshed head
does at the lips: the template's lips meet in a crease its surface goes down into, and the
character's strip there is a fraction of a millimetre wide. Neighbouring points are then bound to
the crease's two sides, and every opening of the mouth tears the strip between them. Measured on
that head (demo line, DDPM-500): 97 triangles flipped or stretched past 3x in 158 of 170 frames,
all along the lip contact line, and the fold guard needed 55 s a shot to unfold them.

At bind time ``characters.binding.torn_points`` finds those points: the ends of an edge that the
template's jaw and mouth poses carry apart by more than 3x its length. The blend replaces the
motion ``d`` of the points within BAND_MM of them (template millimetres, along the character's
surface) by the implicit smoothing ``(I + s W L) d' = d``:

- ``L`` is the graph Laplacian of the character's edges, weighted 1 / length²;
- ``W`` is 1 at the torn points and falls to 0 at the band's edge (smoothstep);
- ``s`` is STRENGTH mm².

Across a 0.2 mm edge, s / length² is 25, so the strip moves as one; across the 1 mm edges around
it, 1, so the blend fades into the bound motion. It is linear in the motion: rest stays rest, and
the same frames give the same bits. It is solved per chunk of frames with one sparse
factorisation, made when the binding is built. A character with no torn point has no blend (the
shipped test characters: the 10k remeshed head and the stylised head).
"""
from __future__ import annotations

import functools
import threading
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as sla
from scipy.sparse.csgraph import dijkstra

from difface_usd.characters.health import unique_edges

BAND_MM = 2.0       # how far from a torn point the blend reaches (template mm, along the surface)
STRENGTH = 1.0      # s, mm²: measured on the 110k head, 0.5-2 and bands of 2 or 4 mm gave the same frames healthy


@dataclass(frozen=True, eq=False)
class CreaseBlend:
    """The band of a character's points whose motion is blended, and how (module docstring)."""

    vertices: np.ndarray        # [B] character point ids, ascending
    weights: np.ndarray         # [B] W, in (0, 1]
    strength: float             # s, mm²
    rest_mm: np.ndarray         # [Vc, 3] the character's rest points in template millimetres
    triangles: np.ndarray       # [T, 3] the character's triangles

    @classmethod
    def for_binding(cls, binding, triangles: np.ndarray, *, vertices: np.ndarray, weights: np.ndarray,
                    strength: float = STRENGTH) -> "CreaseBlend":
        """The blend of ``binding``'s mesh (its ``triangles``) on the band ``vertices``."""
        return cls(np.asarray(vertices, np.int64), np.asarray(weights, np.float64), float(strength),
                   binding.rest_mm, np.asarray(triangles))

    def __bool__(self) -> bool:
        return len(self.vertices) > 0

    @functools.cached_property
    def _solver(self):
        """(factorised band block, the points next to the band, the band's coupling to them [B, A], a lock)."""
        inside = np.zeros(len(self.rest_mm), bool)
        inside[self.vertices] = True
        edges = unique_edges(self.triangles[inside[self.triangles].any(axis=1)])      # the edges at the band
        edges = edges[inside[edges].any(axis=1)]
        length2 = np.sum((self.rest_mm[edges[:, 0]] - self.rest_mm[edges[:, 1]]) ** 2, axis=1)
        n = len(self.rest_mm)
        adjacency = sp.csr_matrix((1.0 / np.maximum(length2, 1e-12), (edges[:, 0], edges[:, 1])), shape=(n, n))
        adjacency = adjacency + adjacency.T
        laplacian = (sp.diags(np.asarray(adjacency.sum(axis=1)).ravel()) - adjacency).tocsr()[self.vertices]
        system = (sp.diags(self.strength * self.weights) @ laplacian).tocsr()        # s W L, band rows
        band = system[:, self.vertices] + sp.identity(len(self.vertices), format="csr")
        coupling = (system @ sp.diags((~inside).astype(np.float64))).tocsc()
        around = np.flatnonzero(np.diff(coupling.indptr))                             # the points next to the band
        return sla.splu(band.tocsc()), around, coupling[:, around].tocsr(), threading.Lock()

    def apply(self, moved: np.ndarray) -> None:
        """Blend ``moved`` [Vc, C, 3] (the bound points' motion, character units) in place."""
        if not self:
            return
        factor, around, coupling, lock = self._solver
        flat = moved.reshape(len(moved), -1)
        rhs = flat[self.vertices].astype(np.float64) - coupling @ flat[around].astype(np.float64)
        with lock:                  # one factorisation, shared by the transfer's threads
            blended = factor.solve(rhs)
        flat[self.vertices] = blended.astype(moved.dtype)


def crease_band(*, rest_mm: np.ndarray, triangles: np.ndarray, torn: np.ndarray,
                moving: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(band point ids ascending, their weights W as float32 values): the points within BAND_MM
    of ``torn`` along the character's edges, W a smoothstep from 1 at a torn point to 0 at BAND_MM;
    only points the binding moves (``moving`` [Vc] bool, None: all), so what stays at rest stays."""
    if len(torn) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.float64)
    edges = unique_edges(triangles)
    length = np.linalg.norm(rest_mm[edges[:, 0]] - rest_mm[edges[:, 1]], axis=1)
    n = len(rest_mm)
    graph = sp.csr_matrix((length, (edges[:, 0], edges[:, 1])), shape=(n, n))
    distance = dijkstra(graph, directed=False, indices=np.asarray(torn), min_only=True, limit=BAND_MM)
    t = np.clip(1.0 - distance / BAND_MM, 0.0, 1.0)
    weights = t * t * (3.0 - 2.0 * t)
    if moving is not None:
        weights[~np.asarray(moving, bool)] = 0.0
    band = np.flatnonzero(weights > 0)
    # rounded as USD stores them (float32), so a fresh binding and one read back blend alike
    return band, weights[band].astype(np.float32).astype(np.float64)
