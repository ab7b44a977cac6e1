"""Healed blinks: the default head's eyelids close without folding or over-stretching a triangle.

The shipped head's ``eyeBlinkLeft`` / ``eyeBlinkRight`` targets (MakeHuman Face Units) fold the
small triangles in the eye corners and stretch the row under the upper-lid crease 4.7x when the
lid closes, so the corpus' ground truth does it and the face model learned it. A healed copy of
each target (``scripts/heal_blinks.py``: the smallest smooth change that keeps every triangle
oriented and every edge within 2.7x of its rest length along the closing path, the lid margin
held) ships as ``healed_blinks.npz``. ``HealedBlinks.apply`` measures how far each frame has
closed each eye (least squares of the displacement around the eye on the targets that move it)
and adds that share of the change: linear in the motion, so rest stays rest, continuous in time
and the same input gives the same bits. Only the vertices the blinks move are touched.
"""
from __future__ import annotations

import functools
import hashlib
from dataclasses import dataclass, replace

import numpy as np

from difface_usd.assets.arkit import ARKIT_INDEX
from difface_usd.assets.deterministic_npz import save_npz
from difface_usd.assets.head import HeadAsset, default_head
from difface_usd.shipped import DATA_DIR

HEALED_PATH = DATA_DIR / "healed_blinks.npz"
HEALED_TARGETS = ("eyeBlinkLeft", "eyeBlinkRight")
MOVES = 1e-7                # m: an offset below this does not move a vertex


def points_hash(points: np.ndarray) -> str:
    a = np.ascontiguousarray(points, dtype=np.float32)
    return hashlib.sha256(str(a.shape).encode() + a.tobytes()).hexdigest()


def write_healed(path, head: HeadAsset, changes: np.ndarray, *, limit: float) -> None:
    """Store ``changes`` [K, V, 3] (healed minus shipped offsets of HEALED_TARGETS) for ``head``."""
    moved = np.flatnonzero(np.abs(changes).sum(axis=(0, 2)) > 0)
    save_npz(path, {"targets": np.array(HEALED_TARGETS), "vertices": moved.astype(np.int32),
                    "changes": changes[:, moved].astype(np.float32), "limit": np.float64(limit),
                    "head_points_sha256": np.array(points_hash(head.points))})


@dataclass(frozen=True, eq=False)
class HealedBlinks:
    vertices: np.ndarray     # [R] vertex ids the changes move
    changes: np.ndarray      # [K, R, 3] healed minus shipped offsets, metres
    rows: np.ndarray         # [K, 3R] each blink's least-squares weight from a displacement on R
    head_hash: str           # points_hash of the rest pose the targets belong to

    def applies_to(self, template: np.ndarray) -> bool:
        """A face model trained on the default head (its template is the shipped rest pose)."""
        return template is not None and points_hash(template) == self.head_hash

    def weights(self, face: np.ndarray, rest: np.ndarray) -> np.ndarray:
        """How far ``face`` [..., V, 3] has closed each eye from ``rest``: [..., K] (1 = the target)."""
        d = (np.asarray(face, np.float64)[..., self.vertices, :] - rest[self.vertices]).reshape(*face.shape[:-2], -1)
        return d @ self.rows.T

    def apply(self, face: np.ndarray, rest: np.ndarray, gate: np.ndarray | None = None) -> np.ndarray:
        """``face`` [S, N, V, 3] with each frame's blinks healed (a new float32 array); ``gate`` [N]
        scales the healing per frame (0 = leave the frame as it is)."""
        amount = self.weights(face, rest)
        if gate is not None:
            amount = amount * gate[None, :, None]
        out = np.array(face, dtype=np.float32)
        out[..., self.vertices, :] += np.einsum("snk,krj->snrj", amount, self.changes).astype(np.float32)
        return out


def _weight_rows(head: HeadAsset, names: tuple[str, ...], vertices: np.ndarray) -> np.ndarray:
    """Least squares over ``vertices`` on every target that moves them; the rows of ``names``."""
    basis = head.basis()[:, vertices].astype(np.float64)                 # [52, R, 3]
    used = np.flatnonzero(np.abs(basis).max(axis=(1, 2)) > MOVES)
    flat = basis[used].reshape(len(used), -1)                            # [U, 3R]
    gram = flat @ flat.T
    solve = np.linalg.solve(gram + 1e-9 * np.trace(gram) / len(used) * np.eye(len(used)), flat)
    where = [int(np.flatnonzero(used == ARKIT_INDEX[n])[0]) for n in names]
    return solve[where]


@functools.cache
def healed_blinks() -> HealedBlinks:
    """The shipped healing for the default head (cached, read-only)."""
    with np.load(HEALED_PATH, allow_pickle=False) as data:
        names = tuple(str(n) for n in data["targets"])
        vertices = data["vertices"].astype(np.int64)
        changes = data["changes"]
        head_hash = str(data["head_points_sha256"])
    head = default_head()
    moved = np.flatnonzero(np.abs(head.basis()[[ARKIT_INDEX[n] for n in names]]).max(axis=(0, 2)) > MOVES)
    region = np.union1d(vertices, moved)
    full = np.zeros((len(names), len(region), 3), np.float32)
    full[:, np.searchsorted(region, vertices)] = changes
    for a in (region, full):
        a.setflags(write=False)
    return HealedBlinks(region, full, _weight_rows(head, names, region), head_hash)


@functools.cache
def healed_head() -> HeadAsset:
    """The default head with its eyeBlink targets healed: what rigs (``difface rig``) and weight
    solves use, so that weights reproduce the engine's healed face and a skel-driven eye closes
    without folding. ``healed_blinks`` itself measures closure on the shipped targets."""
    head, healing = default_head(), healed_blinks()
    shapes = dict(head.blendshapes)
    for k, name in enumerate(HEALED_TARGETS):
        offsets = shapes[name].copy()
        offsets[healing.vertices] += healing.changes[k]
        offsets.setflags(write=False)
        shapes[name] = offsets
    sha = hashlib.sha256((head.sha256 + healed_blinks_digest()).encode()).hexdigest()
    return replace(head, blendshapes=shapes, sha256=sha)


@functools.cache
def healed_blinks_digest() -> str:
    """sha256 of the shipped healing data: in provenance and in every request hash, since it
    shapes the face result (a new healing reruns shots made with the old one)."""
    return hashlib.sha256(HEALED_PATH.read_bytes()).hexdigest()


def known_gate(mask: np.ndarray | None, n_frames: int, radius: float) -> np.ndarray | None:
    """1 away from known frames, 0 on them, a raised cosine over ``radius`` frames between, so a
    pasted keyframe's neighbours hand over to the healed motion without a step."""
    if mask is None or not mask.any():
        return None
    known = np.flatnonzero(mask)
    frames = np.arange(n_frames)
    pos = np.searchsorted(known, frames).clip(1, len(known)) - 1
    nearest = np.minimum(np.abs(frames - known[pos]), np.abs(frames - known[np.minimum(pos + 1, len(known) - 1)]))
    if radius <= 0:
        return (nearest > 0).astype(np.float64)
    t = np.minimum(nearest / radius, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * t)
