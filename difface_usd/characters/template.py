"""The model's template head as the binder uses it: the skin surface, its regions and landmarks."""
from __future__ import annotations

import functools
import hashlib
from dataclasses import dataclass

import numpy as np

from difface_usd.assets import HeadAsset, default_head

MIDLINE = 0.005            # m: |x| below this is on the template's mid-sagittal line


def template_hash(points: np.ndarray) -> str:
    """sha256 of the template's rest points (float32): a binding is made for exactly these."""
    a = np.ascontiguousarray(points, dtype=np.float32)
    return hashlib.sha256(str(a.shape).encode() + a.tobytes()).hexdigest()


@dataclass(frozen=True, eq=False)
class Template:
    points: np.ndarray          # [V, 3] float64, metres, Y up, +Z forward
    faces: np.ndarray           # [F, 3] every triangle of the asset (eyes, teeth, tongue included)
    skin_faces: np.ndarray      # [S] ids into ``faces``: the skin surface characters are bound to
    skin: np.ndarray            # vertex ids of the skin
    regions: dict[str, np.ndarray]
    landmarks: dict[str, int]   # name -> vertex id
    pivot: np.ndarray           # [3] neck pivot
    hash: str

    @property
    def n_vertices(self) -> int:
        return len(self.points)


def _landmarks(points: np.ndarray, regions: dict[str, np.ndarray]) -> dict[str, int]:
    """A handful of named vertices found from the geometry (stable for the shipped head)."""
    def pick(region: str, key, where=None) -> int:
        ids = np.asarray(regions[region])
        if where is not None:
            ids = ids[where(points[ids])]
        return int(ids[np.argmax(key(points[ids]))])

    mid = lambda p: np.abs(p[:, 0]) < MIDLINE  # noqa: E731
    jaw_mid = points[regions["jaw"]][mid(points[regions["jaw"]])]
    front = float(np.median(jaw_mid[:, 2]))
    return {
        "nose_tip": pick("skin", lambda p: p[:, 2], mid),
        "chin": pick("jaw", lambda p: -p[:, 1], lambda p: mid(p) & (p[:, 2] > front)),
        "mouth_corner_left": pick("lips", lambda p: p[:, 0]),
        "mouth_corner_right": pick("lips", lambda p: -p[:, 0]),
        "eye_outer_left": pick("eyelids", lambda p: p[:, 0]),
        "eye_outer_right": pick("eyelids", lambda p: -p[:, 0]),
    }


def template_from_asset(head: HeadAsset) -> Template:
    points = np.asarray(head.points, dtype=np.float64)
    faces = np.asarray(head.faces, dtype=np.int64)
    skin_mask = np.zeros(len(points), bool)
    skin_mask[head.regions["skin"]] = True
    regions = {k: np.asarray(v, dtype=np.int64) for k, v in head.regions.items()}
    return Template(points=points, faces=faces, skin_faces=np.flatnonzero(skin_mask[faces].all(axis=1)),
                    skin=np.flatnonzero(skin_mask), regions=regions, landmarks=_landmarks(points, regions),
                    pivot=np.asarray(head.pivot, dtype=np.float64), hash=template_hash(head.points))


@functools.cache
def default_template() -> Template:
    return template_from_asset(default_head())
