"""The triangle rule a bound character keeps, and the smallest smooth change that keeps it.

The rule (issue #9): no triangle of the character flips or has an edge stretched or squashed past
3x during speech. ``TriangleHealth`` measures it; ``SmoothChange`` solves, on a patch of vertices,
the smallest smooth change of the points that keeps every triangle a margin inside it (oriented
area over MIN_AREA of rest, edges within LIMIT): a penalty method, scipy's L-BFGS-B with analytic
gradients (the stage side does not use torch). The blink repair (``characters.blinks``, once per
character at bind time) and the fold guard (``characters.folds``, per frame at process time) both
solve it.
"""
from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.optimize import minimize

from difface_usd.characters.vectors import cross, cross_rows, dot_rows
from difface_usd.cpus import map_chunks
from difface_usd.polygons import edges_with_counts

LIMIT = 2.7                 # edge ratio the solve keeps within [1/LIMIT, LIMIT] (the rule is 3)
MIN_AREA = 0.2              # oriented area / rest area the solve keeps above (the rule is 0)
PENALTIES = (1e3, 1e4)
MAX_ITERATIONS = 60
TOLERANCE = 1e-6            # L-BFGS-B's ftol: a solve ends once a step lowers the energy by less than this share
                            # (110k head: the fold guard's 4 frames 895 -> 493 steps, the same margins)
ACTIVATIONS = 2             # solves per penalty weight while new terms come near the rule

MEASURE_CHUNK = 16          # frames a measuring thread takes at once
ACTIVE_AREA, ACTIVE_LIMIT = 0.4, 2.3      # a (pose, triangle or edge) term is evaluated once it comes this near the rule


class SmoothChange:
    """The smallest smooth change of one patch of a mesh that keeps its triangles healthy over
    poses ``carried`` [S, V, 3]. Variables [P, J, 3]: each patch vertex's change at J levels, pose
    s getting ``sum_j knot_weights[s, p, j] x[p, j]`` (the blink repair: J closure knots; one
    frame: J = 1). The prior keeps the change smooth over the mesh and small (``anchor`` weights
    vertices), the penalty keeps every oriented area over MIN_AREA of rest and every edge within
    LIMIT. Only the (pose, triangle) and (pose, edge) terms near the rule are evaluated
    (``activate``): most of the patch stays far from folding at most poses."""

    def __init__(self, *, rest: np.ndarray, carried: np.ndarray, knot_weights: np.ndarray,
                 triangles: np.ndarray, patch: np.ndarray, anchor: np.ndarray, scale: float):
        inside = np.zeros(len(rest), bool)
        inside[patch] = True
        self.patch = patch
        self.faces = triangles[inside[triangles].any(axis=1)]
        # only the points the patch's triangles touch are read (a 110k-point frame is not copied
        # per step), the patch's own first: a change is added to a slice, not scattered
        used = np.concatenate([patch, np.setdiff1d(self.faces, patch)])
        self.row_of = np.full(len(rest), -1)
        self.row_of[used] = np.arange(len(used))
        # [3, S, U] unrepaired, component-major: each step gathers its terms' corners per component
        self.carried = np.ascontiguousarray(np.asarray(carried)[:, used].transpose(2, 0, 1), dtype=np.float64)
        self.by_pose = np.ascontiguousarray(knot_weights.transpose(1, 0, 2))   # [P, S, J]
        self.by_knot = np.ascontiguousarray(knot_weights.transpose(1, 2, 0))   # [P, J, S]
        self.edges = unique_edges(self.faces)
        at_rest = TriangleHealth(rest, self.faces)
        self.normal0, self.area0 = at_rest.normal0, at_rest.area0
        self.length0 = np.linalg.norm(rest[self.edges[:, 0]] - rest[self.edges[:, 1]], axis=1)
        index = np.full(len(rest), -1)
        index[patch] = np.arange(len(patch))
        ends = _selector(index[self.edges[:, 0]], len(patch)).T - _selector(index[self.edges[:, 1]], len(patch)).T
        self.smooth = (sp.diags(1.0 / self.length0) @ ends).tocsr()
        self.smooth_norm = float((1.0 / self.length0).sum())
        self.anchor, self.n_rest, self.scale = anchor[:, None], len(rest), scale
        self.tri_terms = self.edge_terms = (np.zeros(0, np.int64), np.zeros(0, np.int64))
        self._terms = self._term_maps()

    def positions(self, x: np.ndarray) -> np.ndarray:
        """[3, S, U] the poses with the change ``x`` added, at the points the patch's triangles
        touch (``row_of`` maps a mesh point to its row; the patch's rows come first)."""
        out = self.carried.copy()
        out[:, :, :len(self.patch)] += np.matmul(self.by_pose, x).transpose(2, 1, 0)
        return out

    def activate(self, x: np.ndarray) -> bool:
        """Add the terms that came near the rule at ``x``; True if any was added."""
        p, f, e = self.positions(x), self.row_of[self.faces], self.row_of[self.edges]
        a = p[:, :, f[:, 0]]
        ratio = dot_rows(cross_rows(p[:, :, f[:, 1]] - a, p[:, :, f[:, 2]] - a), self.normal0.T[:, None]) / self.area0
        d = p[:, :, e[:, 0]] - p[:, :, e[:, 1]]
        r = np.sqrt(dot_rows(d, d)) / self.length0
        added = False
        for name, near in (("tri_terms", ratio < ACTIVE_AREA), ("edge_terms", (r > ACTIVE_LIMIT) | (r < 1.0 / ACTIVE_LIMIT))):
            old = np.zeros_like(near)
            old[getattr(self, name)] = True
            if (near & ~old).any():
                setattr(self, name, np.nonzero(near | old))
                added = True
        self._terms = self._term_maps()
        return added

    def _term_maps(self) -> dict:
        """What each step reads of the active terms: the rows of their corners in the poses
        flattened [S * U] (the triangles' three, the edges' two, and all five joined, where each
        term's gradient lands), rest normals [3, n], areas and edge lengths."""
        (ts, tt), (es, ee) = self.tri_terms, self.edge_terms
        width = self.carried.shape[2]
        tri = np.stack([ts * width + self.row_of[self.faces[tt, k]] for k in range(3)])
        edge = np.stack([es * width + self.row_of[self.edges[ee, k]] for k in range(2)])
        return {"tri": tri, "edge": edge, "all": np.concatenate([*tri, *edge]),
                "normal": np.ascontiguousarray(self.normal0[tt].T), "area": self.area0[tt], "length": self.length0[ee]}

    def prior(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """Smooth over the mesh (edge-length weighted), small (the lid margin held), smooth over knots."""
        p, j, _ = x.shape
        d = (self.smooth @ x.reshape(p, 3 * j)).reshape(-1, j, 3)
        value = float((d * d).sum()) / self.smooth_norm
        grad = 2.0 * (self.smooth.T @ d.reshape(-1, 3 * j)).reshape(p, j, 3) / self.smooth_norm
        value += float((self.anchor[:, None] * x * x).sum()) / self.n_rest
        grad += 2.0 * self.anchor[:, None] * x / self.n_rest
        steps = np.diff(x, axis=1, prepend=0.0)
        value += float((steps * steps).sum()) / self.n_rest
        grad += 2.0 * steps / self.n_rest
        grad[:, :-1] -= 2.0 * steps[:, 1:] / self.n_rest
        return value / self.scale, grad / self.scale

    def penalty(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        """Squared violations of the margins by the active terms at ``x``, and their gradient:
        the terms' corners gathered per component, each term's gradient summed back onto its
        pose's points (``bincount``, in a fixed order: the same bits every run), then through the
        knot weights onto the patch's changes."""
        terms, (_, poses, width) = self._terms, self.carried.shape
        y = self.positions(x).reshape(3, -1)
        a, b, c = (y.take(rows, axis=1) for rows in terms["tri"])
        u, v = b - a, c - a
        n0, area0 = terms["normal"], terms["area"]
        low = np.maximum(MIN_AREA - dot_rows(cross_rows(u, v), n0) / area0, 0.0)
        coef = -2.0 * low / area0
        db, dc = coef * cross_rows(v, n0), coef * cross_rows(n0, u)
        i, j = (y.take(rows, axis=1) for rows in terms["edge"])
        d = i - j
        length = np.sqrt(dot_rows(d, d))
        r = length / terms["length"]
        over, under = np.maximum(r - LIMIT, 0.0), np.maximum(1.0 / LIMIT - r, 0.0)
        dr = ((2.0 * over - 18.0 * under) / (length * terms["length"])) * d
        value = float((low * low).sum() + (over * over).sum() + 9.0 * (under * under).sum())
        g = np.concatenate([-db - dc, db, dc, dr, -dr], axis=1)
        summed = np.stack([np.bincount(terms["all"], weights=g[k], minlength=y.shape[1]) for k in range(3)])
        on_patch = summed.reshape(3, poses, width)[:, :, :len(self.patch)].transpose(2, 1, 0)   # [P, S, 3]
        return value, np.matmul(self.by_knot, on_patch)

    def solve(self, x: np.ndarray, *, penalties: tuple[float, ...] = PENALTIES,
              iterations: int = MAX_ITERATIONS) -> np.ndarray:
        """The change from the start ``x``, the penalty weight raised through ``penalties``, at most
        ``iterations`` L-BFGS-B iterations a solve, each stopped early once a step lowers the
        energy by less than TOLERANCE of it (L-BFGS-B's ``ftol``)."""
        shape = x.shape
        self.activate(x)
        for mu in penalties:
            def energy(flat):
                z = flat.reshape(shape)
                fit, g_fit = self.prior(z)
                pen, g_pen = self.penalty(z)
                return fit + mu * pen, (g_fit + mu * g_pen).ravel()
            for _ in range(ACTIVATIONS):
                x = minimize(energy, x.ravel(), jac=True, method="L-BFGS-B",
                             options={"maxiter": iterations, "maxcor": 20, "ftol": TOLERANCE, "gtol": 1e-12}).x.reshape(shape)
                if not self.activate(x):
                    break
        return x


def _selector(ids: np.ndarray, n: int) -> sp.csr_matrix:
    """[P, n_items] 0/1 map of patch vertices to items (an item whose vertex is outside: no entry)."""
    ok = ids >= 0
    return sp.csr_matrix((np.ones(int(ok.sum())), (ids[ok], np.flatnonzero(ok))), shape=(n, len(ids)))


class TriangleHealth:
    """The rule a character's triangles must keep at every frame: no flip (oriented area at or
    below ``area`` of the rest area) and no edge outside [1/limit, limit] of its rest length."""

    def __init__(self, rest: np.ndarray, triangles: np.ndarray):
        self._by_dtype: dict = {}
        corners = [rest[triangles[:, i]] for i in range(3)]
        self.triangles = triangles
        self.normal0 = cross(corners[1] - corners[0], corners[2] - corners[0])
        self.area0 = np.einsum("ij,ij->i", self.normal0, self.normal0)
        self.length0 = np.stack([np.linalg.norm(corners[(i + 1) % 3] - corners[i], axis=1) for i in range(3)], 1)

    def measure(self, frames: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(oriented area / rest area, the largest edge factor: stretch or squash, whichever is
        worse), both [N, T], for ``frames`` [N, V, 3].

        Component by component in the frames' own precision (float32 frames stay float32), with
        ``take`` gathers, squared lengths and operations in place: the fold guard measures every
        frame of every shot (a gather of [T, 3] rows is 6x slower, measured on a 17k-triangle
        character). Frames are measured in ``cpus.point_threads()`` threads, each frame alone."""
        dtype = np.result_type(np.asarray(frames[:0]).dtype, np.float32)
        ratio = np.empty((len(frames), len(self.triangles)), dtype)
        factor = np.empty_like(ratio)
        constants = self._constants(dtype)

        def chunk(start: int, stop: int) -> None:
            shortest = np.empty(len(self.triangles), dtype)
            for n in range(start, stop):
                self._measure_frame(np.asarray(frames[n], dtype), ratio[n], factor[n], shortest, constants)
                np.maximum(shortest, 1e-30, out=shortest)
                np.divide(1.0, shortest, out=shortest)
                np.maximum(factor[n], shortest, out=factor[n])
                np.sqrt(factor[n], out=factor[n])
        map_chunks(chunk, len(frames), MEASURE_CHUNK)
        return ratio, factor

    def scan(self, frames: np.ndarray, *, area: float, limit: float, rule: float) -> tuple[np.ndarray, np.ndarray]:
        """(near [N, T]: oriented area under ``area`` of rest or an edge factor past ``limit``;
        [N]: the frames where a triangle breaks the rule, a flip or an edge factor past ``rule``)
        for ``frames`` [N, V, 3]: ``measure``'s figures compared in its threads, as squared edge
        factors (no square root, no reciprocal), so no [N, T] figures are kept."""
        dtype = np.result_type(np.asarray(frames[:0]).dtype, np.float32)
        near = np.empty((len(frames), len(self.triangles)), bool)
        breaking = np.zeros(len(frames), bool)
        constants = self._constants(dtype)
        stretch, squash = dtype.type(limit * limit), dtype.type(1.0 / (limit * limit))

        def chunk(start: int, stop: int) -> None:
            ratio, longest, shortest = (np.empty(len(self.triangles), dtype) for _ in range(3))
            flag = np.empty(len(self.triangles), bool)
            for n in range(start, stop):
                self._measure_frame(np.asarray(frames[n], dtype), ratio, longest, shortest, constants)
                breaking[n] = bool(ratio.min(initial=1.0) <= 0.0 or longest.max(initial=1.0) > rule * rule
                                   or shortest.min(initial=1.0) < 1.0 / (rule * rule))
                np.less(ratio, area, out=near[n])
                near[n] |= np.greater(longest, stretch, out=flag)
                near[n] |= np.less(shortest, squash, out=flag)
        map_chunks(chunk, len(frames), MEASURE_CHUNK)
        return near, breaking

    def _constants(self, dtype: np.dtype) -> dict:
        """What every frame's measure reads, in the frames' precision (kept on the instance: a
        per-shot health is dropped with its shot)."""
        key = np.dtype(dtype)
        if key not in self._by_dtype:
            self._by_dtype[key] = {"corners": [np.ascontiguousarray(self.triangles[:, k]) for k in range(3)],
                                   "normal": (self.normal0 / self.area0[:, None]).T.astype(key),
                                   "inverse": (1.0 / self.length0 ** 2).T.astype(key)}
        return self._by_dtype[key]

    @staticmethod
    def _measure_frame(frame: np.ndarray, ratio: np.ndarray, longest: np.ndarray, shortest: np.ndarray, k: dict) -> None:
        """One frame [V, 3] into its rows [T] (their dtype): ``ratio`` (oriented area / rest area),
        ``longest`` and ``shortest`` (the squared edge length factors); ``k``: ``_constants``."""
        n0, inverse = k["normal"], k["inverse"]                                   # n0: rest normal / rest area
        q = np.ascontiguousarray(frame.T)                                         # [3, V]
        a, b, c = (q.take(t, axis=1) for t in k["corners"])
        w = c - b
        b -= a
        c -= a
        u, v = b, c
        np.multiply(u[1] * v[2] - u[2] * v[1], n0[0], out=ratio)
        ratio += (u[2] * v[0] - u[0] * v[2]) * n0[1]
        ratio += (u[0] * v[1] - u[1] * v[0]) * n0[2]
        for i, (e, inv) in enumerate(((u, inverse[0]), (w, inverse[1]), (v, inverse[2]))):
            change = e[0] * e[0]
            change += e[1] * e[1]
            change += e[2] * e[2]
            change *= inv
            if i == 0:
                np.copyto(longest, change)
                np.copyto(shortest, change)
            else:
                np.maximum(longest, change, out=longest)
                np.minimum(shortest, change, out=shortest)

    def breaking(self, frames: np.ndarray, *, area: float = 0.0, limit: float = 3.0) -> np.ndarray:
        """[N, T] bool: which triangles break the rule at each of ``frames`` [N, V, 3]."""
        ratio, factor = self.measure(frames)
        return (ratio <= area) | (factor > limit)


def breaking_triangles(rest: np.ndarray, frames: np.ndarray, triangles: np.ndarray, *,
                       area: float = 0.0, limit: float = 3.0) -> np.ndarray:
    """Ids of ``triangles`` that break the rule (``TriangleHealth``) at some frame of ``frames``."""
    return np.flatnonzero(TriangleHealth(rest, triangles).breaking(frames, area=area, limit=limit).any(axis=0))


def grow_rings(seed: np.ndarray, adjacency: sp.csr_matrix, rings: int) -> np.ndarray:
    reached = np.zeros(adjacency.shape[0], bool)
    reached[seed] = True
    for _ in range(rings):
        reached |= np.asarray(adjacency @ reached.astype(np.float64)).ravel() > 0
    return reached


def vertex_adjacency(triangles: np.ndarray, n: int) -> sp.csr_matrix:
    """[n, n] vertices sharing an edge of ``triangles``."""
    edges = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    return sp.csr_matrix((np.ones(2 * len(edges)), (edges.ravel(), edges[:, ::-1].ravel())), shape=(n, n))


def unique_edges(triangles: np.ndarray) -> np.ndarray:
    """[E, 2] the edges of ``triangles``, each once, lower id first (lexicographic order)."""
    return edges_with_counts(triangles)[0]
