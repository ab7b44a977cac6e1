"""Build the default head asset: a head-and-neck cut of the CC0 MakeHuman mesh with the 52 Face Units.

Everything here is a pure function of anny's data files, so a rebuild reproduces the committed
``difface_usd/data/default_head.npz`` byte for byte.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from difface_usd.assets.anny_source import BaseMesh, anny_root, read_base_mesh, read_face_units
from difface_usd.assets.arkit import ARKIT_NAMES
from difface_usd.assets.deterministic_npz import save_npz

DM_TO_M = 0.1
# Skin below this height (decimetres) is shoulders/torso; every Face Units skin offset lies above 5.78.
NECK_LINE_DM = 5.75
# Helper meshes that deform sensibly with the targets: eyeballs follow eyeLook*, the lower teeth and
# tongue follow jawOpen, the tongue follows tongueOut. Eyelashes are dropped: only one of their two
# strips follows eyeBlink, so half of them would poke through a closed lid.
KEPT_HELPERS = ("helper-l-eye", "helper-r-eye", "helper-upper-teeth", "helper-lower-teeth", "helper-tongue")
PIVOT_JOINT = "joint-head"   # MakeHuman's skull-base joint: mid-sagittal, behind the nose base
MOVED = 1e-6                 # dm; an offset below this is numerical noise in the .target files


def _cut(mesh: BaseMesh) -> tuple[np.ndarray, np.ndarray]:
    """Quads of the head cut and the sorted original vertex ids they use."""
    skin = mesh.quad_groups == "body"
    above = (mesh.points[mesh.quads][..., 1] >= NECK_LINE_DM).all(axis=1)
    keep = (skin & above) | np.isin(mesh.quad_groups, KEPT_HELPERS)
    quads = mesh.quads[keep]
    return quads, np.unique(quads)


def _group_vertices(mesh: BaseMesh, group: str) -> np.ndarray:
    return np.unique(mesh.quads[mesh.quad_groups == group])


def _strongly_moved(offsets: np.ndarray, fraction: float) -> np.ndarray:
    size = np.linalg.norm(offsets, axis=1)
    return np.flatnonzero(size > fraction * size.max())


def _inner_lip_midline(points: np.ndarray, skin: np.ndarray, jaw_open: np.ndarray, count: int = 3):
    """The ``count`` upper-lip and lower-lip midline vertices closest to the other lip.

    The lower lip rides on the jaw (jawOpen moves it by ~4 cm), the upper lip barely moves, so the
    jawOpen offset splits the mid-sagittal mouth vertices into the two lips; where they meet is the
    inner-lip contact line used for lip aperture.
    """
    jaw = np.linalg.norm(jaw_open, axis=1)
    mouth = skin[(np.abs(points[skin, 0]) < 1e-6)]
    lower = mouth[jaw[mouth] > 0.5 * jaw.max()]
    # upper lip: midline vertices just above the lower lip, in front of the incisors
    front = points[lower, 2].min()
    upper = mouth[(jaw[mouth] < 0.1 * jaw.max()) & (points[mouth, 2] >= front)
                  & (points[mouth, 1] >= points[lower, 1].max())]
    gap = np.linalg.norm(points[upper][:, None] - points[lower][None], axis=2)
    upper_mid = upper[np.argsort(gap.min(axis=1), kind="stable")[:count]]
    lower_mid = lower[np.argsort(gap.min(axis=0), kind="stable")[:count]]
    return np.sort(upper_mid), np.sort(lower_mid)


def build_arrays(root: Path | None = None) -> dict[str, np.ndarray]:
    """The npz payload: points, faces, blendshapes [52, V, 3], regions, pivot (metres, Y up)."""
    root = anny_root() if root is None else Path(root)
    mesh = read_base_mesh(root)
    targets = read_face_units(root, len(mesh.points))
    missing = sorted(set(ARKIT_NAMES) - set(targets))
    if missing:
        raise ValueError(f"{root}: Face Units lacks {missing}")
    quads, kept = _cut(mesh)
    remap = np.full(len(mesh.points), -1, dtype=np.int64)
    remap[kept] = np.arange(len(kept))
    quads = remap[quads]
    faces = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]], axis=0)

    points = mesh.points[kept]
    shapes = np.stack([targets[name][kept] for name in ARKIT_NAMES])
    offsets = dict(zip(ARKIT_NAMES, shapes))

    def local(group: str) -> np.ndarray:
        return remap[_group_vertices(mesh, group)]

    skin = remap[np.intersect1d(_group_vertices(mesh, "body"), kept)]
    moved = np.flatnonzero(np.linalg.norm(shapes, axis=2).max(axis=0) > MOVED)
    # The lip rolls move the red of the lips and little else (pucker and funnel drag the cheeks).
    lips_moved = np.union1d(_strongly_moved(offsets["mouthRollUpper"], 0.4),
                            _strongly_moved(offsets["mouthRollLower"], 0.4))
    upper_mid, lower_mid = _inner_lip_midline(points, skin, offsets["jawOpen"])
    eye_left, eye_right = local("helper-l-eye"), local("helper-r-eye")
    regions = {
        "face": moved,
        "skin": skin,
        "lips": np.intersect1d(lips_moved, skin),
        "lip_upper_mid": upper_mid,
        "lip_lower_mid": lower_mid,
        "jaw": np.intersect1d(_strongly_moved(offsets["jawOpen"], 0.2), skin),
        "eyes": np.union1d(eye_left, eye_right),
        "eye_left": eye_left,
        "eye_right": eye_right,
        "eyelids": np.intersect1d(np.union1d(_strongly_moved(offsets["eyeBlinkLeft"], 0.2),
                                             _strongly_moved(offsets["eyeBlinkRight"], 0.2)), skin),
        "teeth_upper": local("helper-upper-teeth"),
        "teeth_lower": local("helper-lower-teeth"),
        "tongue": local("helper-tongue"),
    }
    pivot = mesh.points[_group_vertices(mesh, PIVOT_JOINT)].mean(axis=0)

    arrays: dict[str, np.ndarray] = {
        "points": (points * DM_TO_M).astype(np.float32),
        "faces": faces.astype(np.int32),
        "blendshape_names": np.array(ARKIT_NAMES),
        "blendshapes": (shapes * DM_TO_M).astype(np.float32),
        "region_names": np.array(sorted(regions)),
        "pivot": (pivot * DM_TO_M).astype(np.float32),
        "source": np.array(json.dumps({
            "mesh": "MakeHuman hm08 base mesh (anny/data/mpfb2, CC0 1.0)",
            "targets": "Face Units asset pack by Mika Suominen (anny/data/faceunits01, CC0 1.0)",
            "neck_line_dm": NECK_LINE_DM, "helpers": list(KEPT_HELPERS), "pivot_joint": PIVOT_JOINT,
            "source_vertex_ids": "source_vertex_ids",
        }, sort_keys=True)),
        "source_vertex_ids": kept.astype(np.int32),
    }
    for name in sorted(regions):
        arrays[f"region_{name}"] = np.asarray(regions[name], dtype=np.int32)
    return arrays


def build_head_asset(out: str | Path, root: Path | None = None) -> Path:
    """Build the asset from anny's data and write it to ``out`` (temp file + rename)."""
    return save_npz(out, build_arrays(root))
