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
so rest stays rest, continuous in time, the same input gives the same bits. The solve itself is
``characters.health.SmoothChange``; what a blink cannot anticipate (speech folding a triangle on its
own) is caught per frame by the fold guard (``characters.folds``).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from difface_usd.assets.arkit import ARKIT_INDEX
from difface_usd.assets.healing import HEALED_TARGETS, healed_blinks, healed_head
from difface_usd.characters.health import SmoothChange, TriangleHealth, grow_rings, vertex_adjacency

KNOTS = (0.0, 0.25, 0.5, 0.75, 1.0, 1.2)   # closure levels the change is stored at (0: none)
PATH = (0.125, 0.25, 0.375, 0.5, 0.625, 0.75, 0.875, 1.0, 1.1, 1.2)   # both eyes closing, nothing else
SOLVE_POSES, CHECK_POSES = 24, 192         # random speech poses solved on, and checked after
SEED = 0
SEED_AREA, SEED_LIMIT = 0.25, 2.85   # a triangle past these at some pose seeds the repair patch
RINGS = 3                   # rings of vertices around the seeds that may move
ROUNDS = 2                  # patch grown and solved again while triangles outside it still break
ADDED_POSES = 8             # ... with the checked poses that broke most joining the solve
MARGIN = 0.85               # vertices a blink moves by more than this share of its largest motion: the lid margin
MARGIN_WEIGHT = 100.0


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


def solve_blink_repair(*, rest: np.ndarray, triangles: np.ndarray, carry) -> BlinkRepair:
    """The repair for a character with ``rest`` points and ``triangles``; ``carry`` maps template
    poses [S, Vt, 3] to character points [S, Vc, 3] (the binding's transfer without repair).
    Solved on the "solve" poses, checked on the others; a triangle that still breaks there grows
    the patch and joins the solve (ROUNDS at most)."""
    def carried_poses(kind: str) -> tuple[np.ndarray, np.ndarray]:
        poses, closure = blink_poses(kind)
        return np.asarray(carry(poses), np.float64), closure

    carried, closure = carried_poses("solve")
    moving = _moved(np.linalg.norm(carried - rest, axis=-1))
    live = triangles[moving[triangles].any(axis=1)]
    check, check_closure = carried_poses("check")
    closed = _eye_motion(rest=rest, carry=carry)
    blinking = _moved(closed)
    # only triangles a blink moves are measured: a fold elsewhere at a speech pose is the fold guard's
    # (characters.folds)
    live = live[blinking[live].any(axis=1)]
    health = TriangleHealth(rest, live)
    seeds = live[health.breaking(np.concatenate([carried, check]), area=SEED_AREA, limit=SEED_LIMIT).any(axis=0)]
    if len(seeds) == 0:
        return BlinkRepair.empty()
    adjacency = vertex_adjacency(triangles, len(rest))
    empty = BlinkRepair.empty()
    owner = np.argmax(closed, axis=0)                                       # the eye that moves each vertex
    margin = closed.max(axis=0) > MARGIN * closed.max()
    scale = float(closed.max()) ** 2
    region, x, patch = np.zeros(len(rest), bool), None, np.zeros(0, np.int64)
    for _ in range(ROUNDS):
        region |= grow_rings(np.unique(seeds), adjacency, RINGS) & moving
        previous, patch = patch, np.flatnonzero(region)
        weights = empty.closure_weights(closure)[:, owner[patch]]          # [S, P, J]
        problem = SmoothChange(rest=rest, carried=carried, knot_weights=weights, triangles=triangles, patch=patch,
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


def repair_check(binding, triangles: np.ndarray) -> dict:
    """How a bound character's blink repair does on the poses it is checked on (``blink_poses("check")``):
    of its triangles a closing eye moves (``triangles`` with a moving corner and a blinking one),
    how many break the rule at some pose and at how many poses. What is left, the fold guard
    unfolds at process time; ``benchmarks/bench_bind.py`` prints it."""
    rest = np.asarray(binding.rest, np.float64)
    blinking = _moved(_eye_motion(rest=rest, carry=lambda poses: binding.transfer(poses, repaired=False)))
    live = triangles[(binding.weights > 0)[triangles].any(axis=1) & blinking[triangles].any(axis=1)]
    breaking = TriangleHealth(rest, live).breaking(binding.transfer(blink_poses("check")[0]))
    return {"blinkTriangles": len(live), "trianglesBreaking": int(breaking.any(axis=0).sum()),
            "posesBreaking": int(breaking.any(axis=1).sum()), "poses": CHECK_POSES}


def _moved(distance: np.ndarray) -> np.ndarray:
    """[V] the points some pose of ``distance`` [S, V] moves: past 1e-6 of the largest move (less is
    rounding, not motion)."""
    largest = distance.max(axis=0)
    return largest > 1e-6 * max(float(largest.max()), 1e-30)


def _eye_motion(*, rest: np.ndarray, carry) -> np.ndarray:
    """[K, V] how far each eye's full closure alone (HEALED_TARGETS order) carries each point."""
    return np.stack([np.linalg.norm(carry(_one_eye(k))[0] - rest, axis=-1) for k in range(len(HEALED_TARGETS))])


def _one_eye(k: int) -> np.ndarray:
    head = healed_head()
    return (np.asarray(head.points, np.float64) + head.blendshapes[HEALED_TARGETS[k]])[None]


def _repair(patch: np.ndarray, owner: np.ndarray, x: np.ndarray) -> BlinkRepair:
    changes = np.zeros((len(HEALED_TARGETS), x.shape[1], len(patch), 3))
    for k in range(len(HEALED_TARGETS)):
        changes[k][:, owner == k] = x[owner == k].transpose(1, 0, 2)
    # rounded as USD stores it (float32), so a fresh binding and one read back repair alike
    return BlinkRepair(patch, changes.astype(np.float32).astype(np.float64), np.asarray(KNOTS, np.float32).astype(np.float64))
