"""The fold guard: a bound character's triangles stay healthy on every frame of a shot.

The blink repair (``characters.blinks``) anticipates the eyelids once, at bind time. Speech can
still fold a triangle where the model moves outside what a pose-keyed repair can foresee: measured,
a jaw triangle under the stylised head's chin in 2 of 40 unseen-voice clips, from the model's
motion off the ARKit span (its ARKit projection carried onto the character does not fold). So at
process time, after the transfer, the resampling onto the shot and the keyframe blending,
``FoldGuard.apply`` finds the runs of frames where a triangle comes inside the solve's margin
(oriented area under MIN_AREA of rest, or an edge past LIMIT) and, in a run that breaks the rule
somewhere (a flip, an edge past 3x), adds to each frame, on a few rings of vertices around those
triangles, the smallest smooth change that keeps them outside the margin (``health.SmoothChange``).
Every other frame, and every keyframe and kept frame, is left bit for bit. The change is zero as a
triangle enters the margin and grows with how far past it the frame would go, so it is continuous
in time; the same frames give the same bits. Measuring every frame costs about 0.6 ms a frame
for 17k moving triangles; a run's solve about 0.1 s a frame, for the few frames that need it.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from difface_usd.characters.health import LIMIT, MIN_AREA, SmoothChange, TriangleHealth, grow_rings, vertex_adjacency

RINGS = 3           # rings of vertices around the triangles in the margin that may move
ROUNDS = 2          # patch grown and the frames solved again while a triangle still breaks the rule
WARM_ITERATIONS = 20    # a run's later frames start from the frame before's change: a few iterations do
                        # (measured on a folding blink: 2.6 -> 1.5 s for 19 frames, every frame unfolded)
PENALTIES = (1e2, 1e3, 1e4, 1e5)   # raised further than the blink repair's: a frame can come deeply folded
                                   # (110k head, DDPM-500 demo take: area to -12x; 1e3, 1e4 left 2 frames folded)
RULE = 3.0          # the rule's edge factor (and no flip)
SETTINGS = {"rings": RINGS, "rounds": ROUNDS, "minArea": MIN_AREA, "limit": LIMIT,   # in the request hash
            "warmIterations": WARM_ITERATIONS, "penalties": list(PENALTIES)}


@dataclass(frozen=True)
class Guarded:
    """What the guard did to one sample's frames."""

    points: np.ndarray                # [N, V, 3] the frames, guarded (same dtype; the array given where none changed)
    frames: tuple[int, ...]           # frames it changed
    unresolved: tuple[int, ...]       # frames where a triangle still breaks the rule after it
    max_change: float                 # largest point change, the mesh's units


@dataclass(frozen=True, eq=False)
class FoldGuard:
    """The guard for one character mesh: ``rest`` [V, 3], the triangles with a moving corner."""

    rest: np.ndarray
    moving: np.ndarray               # [V] bool: vertices the binding moves (the others stay at rest)
    triangles: np.ndarray            # [T, 3] triangles with a moving corner
    adjacency: sp.csr_matrix
    scale: float                     # squared median rest edge: the prior's unit

    @classmethod
    def for_mesh(cls, *, rest: np.ndarray, triangles: np.ndarray, moving: np.ndarray) -> "FoldGuard":
        rest = np.asarray(rest, np.float64)
        live = triangles[moving[triangles].any(axis=1)]
        edge = np.linalg.norm(rest[live[:, 0]] - rest[live[:, 1]], axis=1) if len(live) else np.ones(1)
        return cls(rest, moving, live, vertex_adjacency(triangles, len(rest)), float(np.median(edge)) ** 2)

    @classmethod
    def for_binding(cls, binding, triangles: np.ndarray) -> "FoldGuard":
        """The guard of a bound mesh (``characters.Binding``) with these ``triangles``: its rest,
        the points its binding moves."""
        return cls.for_mesh(rest=binding.rest, triangles=triangles, moving=binding.weights > 0)

    @functools.cached_property
    def health(self) -> TriangleHealth:
        return TriangleHealth(self.rest, self.triangles)

    def _moving_in(self, frames: np.ndarray) -> TriangleHealth:
        """The health of the triangles with a corner off rest in some of ``frames``: the others
        are at rest in every frame, and rest keeps the rule (the back of the head, a third of the
        110k head's triangles in a face take, is not measured)."""
        rest = self.rest.astype(np.asarray(frames[:0]).dtype)
        off = np.zeros(rest.shape, bool)
        for frame in frames:
            off |= frame != rest                   # reduced over the 3 components once, after the frames
        moving = off.any(axis=1)[self.triangles].any(axis=1)
        return self.health if moving.all() else TriangleHealth(self.rest, self.triangles[moving])

    def apply(self, frames: np.ndarray, *, fixed=(), ease: float = 0.0, in_place: bool = False) -> Guarded:
        """``frames`` [N, V, 3] with each run of frames inside the margin that breaks the rule
        somewhere guarded; ``fixed``: frame ids left exactly as they are (keyframes, kept frames),
        the change eased out toward them over ``ease`` frames (raised cosine): a key that folds
        is met without a pop, its neighbours following it. ``in_place``: the changed frames are
        written into ``frames`` itself (a caller that owns them: a 110k-point shot is 225 MB
        a sample, and the guard changes a few frames of it)."""
        health = self._moving_in(frames)
        triangles = health.triangles
        near, breaking = health.scan(frames, area=MIN_AREA, limit=LIMIT, rule=RULE)    # [N, T], [N]
        near[list(fixed)] = False
        todo = _runs_breaking(near.any(axis=1), breaking & near.any(axis=1))
        if len(todo) == 0:
            return Guarded(frames, (), (), 0.0)
        given = frames[todo]                            # the frames as they came (a copy), [len(todo), V, 3]
        out = frames if in_place else frames.copy()
        # one patch for the whole shot: neighbouring frames change the same vertices
        region = grow_rings(np.unique(triangles[near[todo].any(axis=0)]), self.adjacency, RINGS) & self.moving
        pending = todo
        for _ in range(ROUNDS):
            patch, x, previous = np.flatnonzero(region), None, None
            local = TriangleHealth(self.rest, self.triangles[np.isin(self.triangles, patch).any(axis=1)])
            for f in pending:
                frame = np.asarray(given[np.searchsorted(todo, f)], np.float64)
                # a run's next frame starts from the frame before's change, at the final penalty; where
                # that leaves it breaking the rule (the frame moved too far), it is solved from scratch
                x = self._solve(frame, patch, x if previous == f - 1 else None)
                if previous == f - 1 and local.breaking((frame + x)[None], limit=RULE).any():
                    x = self._solve(frame, patch, None)
                out[f], previous = (frame + x).astype(out.dtype), f
            breaking = health.breaking(out[pending], limit=RULE)
            pending = pending[breaking.any(axis=1)]
            if len(pending) == 0:
                break
            region |= grow_rings(np.unique(triangles[breaking.any(axis=0)]), self.adjacency, RINGS) & self.moving
        if fixed and ease > 0:
            weight = _eased(len(frames), sorted(fixed), ease)[todo]
            out[todo] = (given + weight[:, None, None] * (out[todo].astype(np.float64) - given)).astype(out.dtype)
            pending = todo[health.breaking(out[todo], limit=RULE).any(axis=1)]
        change = np.linalg.norm(out[todo].astype(np.float64) - given, axis=-1).max()
        return Guarded(out, tuple(int(f) for f in todo), tuple(int(f) for f in pending), float(change))

    def _solve(self, frame: np.ndarray, patch: np.ndarray, start: np.ndarray | None) -> np.ndarray:
        """[V, 3] the change of ``frame`` on ``patch``, from ``start`` (a neighbouring frame's) or none."""
        problem = SmoothChange(rest=self.rest, carried=frame[None], knot_weights=np.ones((1, len(patch), 1)),
                               triangles=self.triangles, patch=patch, anchor=np.ones(len(patch)), scale=self.scale)
        if start is None:
            x = problem.solve(np.zeros((len(patch), 1, 3)), penalties=PENALTIES)
        else:
            x = problem.solve(start[patch][:, None], penalties=PENALTIES[-1:], iterations=WARM_ITERATIONS)
        change = np.zeros_like(frame)
        change[patch] = x[:, 0]
        return change


def _runs_breaking(near: np.ndarray, breaking: np.ndarray) -> np.ndarray:
    """Frame ids of each run of consecutive ``near`` frames [N] that holds a ``breaking`` one: a
    run that comes near the rule and leaves without breaking it is left alone, and a solved run
    starts where its triangles enter the margin, so the change grows from nothing."""
    edges = np.diff(np.concatenate([[0], near.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return np.concatenate([np.arange(a, b) for a, b in zip(starts, ends) if breaking[a:b].any()]
                          + [np.zeros(0, np.int64)]).astype(np.int64)


def _eased(n: int, fixed: list[int], ease: float) -> np.ndarray:
    """[n] 0 at each fixed frame rising to 1 ``ease`` frames from the nearest (raised cosine)."""
    distance = np.abs(np.arange(n)[:, None] - np.asarray(fixed)[None]).min(axis=1)
    return 0.5 * (1 - np.cos(np.pi * np.minimum(distance, ease) / ease))
