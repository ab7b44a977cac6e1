"""Blink repair for a bound character: its own eye corners close without folding.

The template's healed blinks (``assets.healing``) keep every template triangle healthy, but a
character triangle samples the template's motion at its three corners: where the character's
triangles are larger than the template's (a decimated head) or sit off the template's surface (a
bigger eye), the closing lid can still fold one or squash an edge past 3x. ``solve_blink_repair``
runs at bind time: it carries the template's closing path (both eyes and each alone, with the gaze,
brow and mouth poses speech mixes in) onto the character, finds the triangles that break the
rule, and solves, on a few rings around them only, the smallest smooth change of the character's
points that keeps them healthy. The change is stored per eye at a few closure levels (``KNOTS``)
and applied at process time by ``BlinkRepair.apply``, interpolated at each frame's measured
closure (the engine's own least-squares measure, ``HealedBlinks.weights``): zero with open eyes,
so rest stays rest, continuous in time, the same input gives the same bits. Penalty method,
scipy's L-BFGS-B with analytic gradients (the stage side does not use torch).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.optimize import minimize

from difface_usd.assets.arkit import ARKIT_INDEX
from difface_usd.assets.healing import HEALED_TARGETS, healed_blinks, healed_head
from difface_usd.characters.vectors import cross

KNOTS = (0.0, 0.25, 0.5, 0.75, 1.0, 1.2)   # closure levels the change is stored at (0: none)
PATH = (0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875, 1.0, 1.1, 1.2)   # both eyes closing, nothing else
SOLVE_POSES, CHECK_POSES = 24, 192         # random speech poses solved on, and checked after
SEED = 0
LIMIT = 2.7                 # edge ratio the solve keeps within [1/LIMIT, LIMIT] (the rule is 3)
MIN_AREA = 0.2              # oriented area / rest area the solve keeps above (the rule is 0)
SEED_AREA, SEED_LIMIT = 0.25, 2.85   # a triangle past these at some pose seeds the repair patch
RINGS = 3                   # rings of vertices around the seeds that may move
ROUNDS = 2                  # patch grown and solved again while triangles outside it still break
ADDED_POSES = 8             # ... with the checked poses that broke most joining the solve
MARGIN = 0.85               # vertices a blink moves by more than this share of its largest motion: the lid margin
MARGIN_WEIGHT = 100.0
PENALTIES = (1e3, 1e4)
MAX_ITERATIONS = 60
ACTIVATIONS = 2             # solves per penalty weight while new terms come near the rule


@dataclass(frozen=True, eq=False)
class BlinkRepair:
    """Per-eye changes of a character's points at each closure level after the first of ``knots``."""

    vertices: np.ndarray        # [R] character vertex ids the repair moves
    changes: np.ndarray         # [K, J, R, 3] eye (HEALED_TARGETS order), knot, vertex; character units
    knots: np.ndarray           # [J + 1] closure levels, the first 0

    @classmethod
    def empty(cls) -> "BlinkRepair":
        return cls(np.zeros(0, np.int64), np.zeros((len(HEALED_TARGETS), len(KNOTS) - 1, 0, 3)),
                   np.asarray(KNOTS, np.float64))

    def __bool__(self) -> bool:
        return len(self.vertices) > 0

    def closure_weights(self, closure: np.ndarray) -> np.ndarray:
        """``closure`` [...] -> [..., J] piecewise-linear weights of the knots after the first
        (clamped to the knots' range: a frame past the last level keeps the last change)."""
        knots = self.knots
        m = np.clip(np.asarray(closure, np.float64), knots[0], knots[-1])
        j = np.clip(np.searchsorted(knots, m, side="right") - 1, 0, len(knots) - 2)
        t = (m - knots[j]) / (knots[j + 1] - knots[j])
        out = np.zeros((*m.shape, len(knots)))
        np.put_along_axis(out, j[..., None], (1 - t)[..., None], axis=-1)
        np.put_along_axis(out, j[..., None] + 1, t[..., None], axis=-1)
        return out[..., 1:]

    def offsets_at(self, closure: np.ndarray) -> np.ndarray:
        """[..., R, 3] change of the repaired vertices at each eye's closure [..., K]."""
        return np.einsum("...kj,kjrc->...rc", self.closure_weights(closure), self.changes)

    def offsets(self, template_frames: np.ndarray, template_rest: np.ndarray) -> np.ndarray:
        """[..., R, 3] change of the repaired vertices for deformed template points [..., Vt, 3]."""
        return self.offsets_at(healed_blinks().weights(template_frames, template_rest))

    def apply(self, points: np.ndarray, template_frames: np.ndarray, template_rest: np.ndarray) -> np.ndarray:
        """Character ``points`` [..., Vc, 3] (float32, in place) with the repair of each frame added."""
        if self:
            points[..., self.vertices, :] += self.offsets(template_frames, template_rest).astype(points.dtype)
        return points


def _speech_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    """[n, 52] ARKit weights: eyes at any closure (mostly together, sometimes one alone) with what
    speech mixes in, at the corpus' ranges: gaze, jaw, smile, pucker, brows, cheek squint."""
    w = np.zeros((n, len(ARKIT_INDEX)))
    closure = rng.uniform(0.0, max(KNOTS), n)
    other = closure * np.where(rng.uniform(size=n) < 0.15, 0.0, rng.uniform(0.9, 1.0, n))
    swap = rng.uniform(size=n) < 0.5
    w[:, ARKIT_INDEX["eyeBlinkLeft"]] = np.where(swap, other, closure)
    w[:, ARKIT_INDEX["eyeBlinkRight"]] = np.where(swap, closure, other)
    gx, gy = rng.normal(0, 0.12, n).clip(-0.3, 0.3), rng.normal(0, 0.09, n).clip(-0.3, 0.3)
    for side in ("Left", "Right"):
        w[:, ARKIT_INDEX["eyeLookUp" + side]], w[:, ARKIT_INDEX["eyeLookDown" + side]] = gy.clip(0), (-gy).clip(0)
    w[:, ARKIT_INDEX["eyeLookOutLeft"]] = w[:, ARKIT_INDEX["eyeLookInRight"]] = (-gx).clip(0)
    w[:, ARKIT_INDEX["eyeLookInLeft"]] = w[:, ARKIT_INDEX["eyeLookOutRight"]] = gx.clip(0)
    w[:, ARKIT_INDEX["jawOpen"]] = rng.uniform(0, 0.4, n)
    smile = rng.uniform(0, 0.3, n) * (rng.uniform(size=n) < 0.6)
    for side in ("Left", "Right"):
        w[:, ARKIT_INDEX["mouthSmile" + side]] = smile
        w[:, ARKIT_INDEX["cheekSquint" + side]] = 0.3 * smile
    w[:, ARKIT_INDEX["mouthPucker"]] = rng.uniform(0, 0.5, n) * (rng.uniform(size=n) < 0.3)
    brows = rng.uniform(0, 0.5, n) * (rng.uniform(size=n) < 0.5)
    for name in ("browInnerUp", "browOuterUpLeft", "browOuterUpRight"):
        w[:, ARKIT_INDEX[name]] = brows
    return w


@functools.cache
def blink_poses(kind: str = "solve") -> tuple[np.ndarray, np.ndarray]:
    """(template poses [S, Vt, 3], their measured closure [S, K]): the poses the repair is solved
    on (``"solve"``: the bare closing path and random speech poses) or checked on (``"check"``:
    other random speech poses). Seeded: the same poses on every machine."""
    head = healed_head()
    rest = np.asarray(head.points, np.float64)
    rng = np.random.default_rng([SEED, 0 if kind == "solve" else 1])
    weights = _speech_poses(rng, SOLVE_POSES if kind == "solve" else CHECK_POSES)
    if kind == "solve":
        path = np.zeros((len(PATH), len(ARKIT_INDEX)))
        for name in HEALED_TARGETS:
            path[:, ARKIT_INDEX[name]] = PATH
        weights = np.concatenate([path, weights])
    poses = rest + np.einsum("sn,nvc->svc", weights, head.basis().astype(np.float64))
    closure = healed_blinks().weights(poses, rest)
    for a in (poses, closure):
        a.setflags(write=False)
    return poses, closure


ACTIVE_AREA, ACTIVE_LIMIT = 0.4, 2.3      # a (pose, triangle or edge) term is evaluated once it comes this near the rule


class _Problem:
    """The penalty problem on one patch of the character: variables [P, J, 3] (each patch vertex's
    change at each knot, for the eye that moves it most). Only the (pose, triangle) and (pose,
    edge) terms near the rule are evaluated (``activate``): most of the patch stays far from
    folding at most poses."""

    def __init__(self, *, rest: np.ndarray, carried: np.ndarray, knot_weights: np.ndarray,
                 triangles: np.ndarray, patch: np.ndarray, anchor: np.ndarray, scale: float):
        inside = np.zeros(len(rest), bool)
        inside[patch] = True
        self.carried, self.patch = carried, patch                             # [S, Vc, 3] unrepaired
        self.knot_weights = knot_weights                                      # [S, P, J]
        self.faces = triangles[inside[triangles].any(axis=1)]
        f = self.faces
        self.edges = np.unique(np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1), axis=0)
        at_rest = TriangleHealth(rest, f)
        self.normal0, self.area0 = at_rest.normal0, at_rest.area0
        self.length0 = np.linalg.norm(rest[self.edges[:, 0]] - rest[self.edges[:, 1]], axis=1)
        self.index = np.full(len(rest), -1)
        self.index[patch] = np.arange(len(patch))
        ends = _selector(self.index[self.edges[:, 0]], len(patch)).T - _selector(self.index[self.edges[:, 1]], len(patch)).T
        self.smooth = (sp.diags(1.0 / self.length0) @ ends).tocsr()
        self.smooth_norm = float((1.0 / self.length0).sum())
        self.anchor, self.n_rest, self.scale = anchor[:, None], len(rest), scale
        self.tri_terms = self.edge_terms = (np.zeros(0, np.int64), np.zeros(0, np.int64))

    def positions(self, x: np.ndarray) -> np.ndarray:
        """[S, Vc, 3] the poses with the change ``x`` added."""
        out = self.carried.copy()
        out[:, self.patch] += np.matmul(self.knot_weights.transpose(1, 0, 2), x).transpose(1, 0, 2)
        return out

    def activate(self, x: np.ndarray) -> bool:
        """Add the terms that came near the rule at ``x``; True if any was added."""
        p, f, e = self.positions(x), self.faces, self.edges
        ratio = (cross(p[:, f[:, 1]] - p[:, f[:, 0]], p[:, f[:, 2]] - p[:, f[:, 0]]) * self.normal0).sum(-1) / self.area0
        r = np.linalg.norm(p[:, e[:, 0]] - p[:, e[:, 1]], axis=-1) / self.length0
        added = False
        for name, near in (("tri_terms", ratio < ACTIVE_AREA), ("edge_terms", (r > ACTIVE_LIMIT) | (r < 1.0 / ACTIVE_LIMIT))):
            old = np.zeros_like(near)
            old[getattr(self, name)] = True
            if (near & ~old).any():
                setattr(self, name, np.nonzero(near | old))
                added = True
        self._corners = self._corner_maps()
        return added

    def _corner_maps(self) -> dict:
        """Per corner of each active term: its pose, unrepaired point, knot weights, patch vertex map."""
        (ts, tt), (es, ee) = self.tri_terms, self.edge_terms
        out = {}
        for name, (poses, verts) in {"a": (ts, self.faces[tt, 0]), "b": (ts, self.faces[tt, 1]), "c": (ts, self.faces[tt, 2]),
                                     "i": (es, self.edges[ee, 0]), "j": (es, self.edges[ee, 1])}.items():
            local = self.index[verts]
            ok = local >= 0
            weights = np.zeros((len(verts), self.knot_weights.shape[2]))
            weights[ok] = self.knot_weights[poses[ok], local[ok]]
            out[name] = (self.carried[poses, verts], weights, np.where(ok, local, 0), _selector(local, len(self.patch)))
        return out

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
        corners = self._corners
        point = {k: base + np.einsum("nj,njc->nc", w, x[local]) for k, (base, w, local, _) in corners.items()}
        tt, ee = self.tri_terms[1], self.edge_terms[1]
        u, v = point["b"] - point["a"], point["c"] - point["a"]
        n0, area0 = self.normal0[tt], self.area0[tt]
        low = np.maximum(MIN_AREA - (cross(u, v) * n0).sum(-1) / area0, 0.0)
        coef = (-2.0 * low / area0)[:, None]
        db, dc = coef * cross(v, n0), coef * cross(n0, u)
        d = point["i"] - point["j"]
        length = np.sqrt((d * d).sum(-1))
        r = length / self.length0[ee]
        over, under = np.maximum(r - LIMIT, 0.0), np.maximum(1.0 / LIMIT - r, 0.0)
        dr = ((2.0 * over - 18.0 * under) / (length * self.length0[ee]))[:, None] * d
        value = float((low * low).sum() + (over * over).sum() + 9.0 * (under * under).sum())
        grad = np.zeros_like(x)
        for k, g in (("a", -db - dc), ("b", db), ("c", dc), ("i", dr), ("j", -dr)):
            _, w, _, select = corners[k]
            grad += (select @ (w[:, :, None] * g[:, None, :]).reshape(len(g), -1)).reshape(x.shape)
        return value, grad

    def solve(self, x: np.ndarray) -> np.ndarray:
        shape = x.shape
        self.activate(x)
        for mu in PENALTIES:
            def energy(flat):
                z = flat.reshape(shape)
                fit, g_fit = self.prior(z)
                pen, g_pen = self.penalty(z)
                return fit + mu * pen, (g_fit + mu * g_pen).ravel()
            for _ in range(ACTIVATIONS):
                x = minimize(energy, x.ravel(), jac=True, method="L-BFGS-B",
                             options={"maxiter": MAX_ITERATIONS, "maxcor": 20, "ftol": 1e-15, "gtol": 1e-12}).x.reshape(shape)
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
        corners = [rest[triangles[:, i]] for i in range(3)]
        self.triangles = triangles
        self.normal0 = cross(corners[1] - corners[0], corners[2] - corners[0])
        self.area0 = np.einsum("ij,ij->i", self.normal0, self.normal0)
        self.length0 = np.stack([np.linalg.norm(corners[(i + 1) % 3] - corners[i], axis=1) for i in range(3)], 1)

    def breaking(self, frames: np.ndarray, *, area: float = 0.0, limit: float = 3.0) -> np.ndarray:
        """[N, T] bool: which triangles break the rule at each of ``frames`` [N, V, 3]."""
        t = self.triangles
        out = np.empty((len(frames), len(t)), bool)
        for n, frame in enumerate(frames):
            c = [frame[t[:, i]] for i in range(3)]
            ratio = np.einsum("ij,ij->i", cross(c[1] - c[0], c[2] - c[0]), self.normal0) / self.area0
            length = np.stack([np.linalg.norm(c[(i + 1) % 3] - c[i], axis=1) for i in range(3)], 1) / self.length0
            out[n] = (ratio <= area) | (length > limit).any(axis=1) | (length < 1.0 / limit).any(axis=1)
        return out


def breaking_triangles(rest: np.ndarray, frames: np.ndarray, triangles: np.ndarray, *,
                       area: float = 0.0, limit: float = 3.0) -> np.ndarray:
    """Ids of ``triangles`` that break the rule (``TriangleHealth``) at some frame of ``frames``."""
    return np.flatnonzero(TriangleHealth(rest, triangles).breaking(frames, area=area, limit=limit).any(axis=0))


def _grow(seed: np.ndarray, adjacency: sp.csr_matrix, rings: int) -> np.ndarray:
    reached = np.zeros(adjacency.shape[0], bool)
    reached[seed] = True
    for _ in range(rings):
        reached |= np.asarray(adjacency @ reached.astype(np.float64)).ravel() > 0
    return reached


def solve_blink_repair(*, rest: np.ndarray, triangles: np.ndarray, carry) -> BlinkRepair:
    """The repair for a character with ``rest`` points and ``triangles``; ``carry`` maps template
    poses [S, Vt, 3] to character points [S, Vc, 3] (the binding's transfer without repair).
    Solved on the "solve" poses, checked on the others; a triangle that still breaks there grows
    the patch and joins the solve (ROUNDS at most)."""
    def carried_poses(kind: str) -> tuple[np.ndarray, np.ndarray]:
        poses, closure = blink_poses(kind)
        return np.asarray(carry(poses), np.float64), closure

    carried, closure = carried_poses("solve")
    moves = np.linalg.norm(carried - rest, axis=-1).max(axis=0)
    moving = moves > 1e-6 * max(float(moves.max()), 1e-30)
    live = triangles[moving[triangles].any(axis=1)]
    check, check_closure = carried_poses("check")
    health = TriangleHealth(rest, live)
    seeds = live[health.breaking(np.concatenate([carried, check]), area=SEED_AREA, limit=SEED_LIMIT).any(axis=0)]
    if len(seeds) == 0:
        return BlinkRepair.empty()
    edges = np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]])
    adjacency = sp.csr_matrix((np.ones(2 * len(edges)), (edges.ravel(), edges[:, ::-1].ravel())),
                              shape=(len(rest), len(rest)))
    empty = BlinkRepair.empty()
    closed = np.stack([np.linalg.norm(carry(_one_eye(k))[0] - rest, axis=-1) for k in range(len(HEALED_TARGETS))])
    owner = np.argmax(closed, axis=0)                                       # the eye that moves each vertex
    margin = closed.max(axis=0) > MARGIN * closed.max()
    scale = float(closed.max()) ** 2
    region, x, patch = np.zeros(len(rest), bool), None, np.zeros(0, np.int64)
    for _ in range(ROUNDS):
        region |= _grow(np.unique(seeds), adjacency, RINGS) & moving
        previous, patch = patch, np.flatnonzero(region)
        weights = empty.closure_weights(closure)[:, owner[patch]]          # [S, P, J]
        problem = _Problem(rest=rest, carried=carried, knot_weights=weights, triangles=triangles, patch=patch,
                           anchor=np.where(margin[patch], MARGIN_WEIGHT, 1.0), scale=scale)
        start = np.zeros((len(patch), weights.shape[2], 3))
        if x is not None:
            start[np.searchsorted(patch, previous)] = x
        x = problem.solve(start)
        repair = _repair(patch, owner[patch], x)
        fixed = check.copy()
        fixed[:, patch] += repair.offsets_at(check_closure)
        breaking = health.breaking(fixed)                                    # [N, T]
        if not breaking.any():
            break
        seeds = live[breaking.any(axis=0)]
        broken = breaking.sum(axis=1)
        worst = np.argsort(-broken, kind="stable")[:min(ADDED_POSES, int((broken > 0).sum()))]
        carried, closure = np.concatenate([carried, check[worst]]), np.concatenate([closure, check_closure[worst]])
    return repair


def _one_eye(k: int) -> np.ndarray:
    head = healed_head()
    return (np.asarray(head.points, np.float64) + head.blendshapes[HEALED_TARGETS[k]])[None]


def _repair(patch: np.ndarray, owner: np.ndarray, x: np.ndarray) -> BlinkRepair:
    changes = np.zeros((len(HEALED_TARGETS), x.shape[1], len(patch), 3))
    for k in range(len(HEALED_TARGETS)):
        changes[k][:, owner == k] = x[owner == k].transpose(1, 0, 2)
    # rounded as USD stores it (float32), so a fresh binding and one read back repair alike
    return BlinkRepair(patch, changes.astype(np.float32).astype(np.float64), np.asarray(KNOTS, np.float32).astype(np.float64))
