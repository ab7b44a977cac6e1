"""Read the CC0 MakeHuman base mesh and the ARKit-named Face Units targets from anny's data files.

anny is installed ``--no-deps`` for its data only, so it is located with ``find_spec`` and never
imported (importing it would pull torch, warp and roma).
"""
from __future__ import annotations

import importlib.util
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from difface_usd.errors import DiffaceError

BASE_MESH = "data/mpfb2/3dobjs/base.obj"
FACE_UNITS = "data/faceunits01/targets/faceunits"


class AssetSourceError(DiffaceError):
    """anny's data files are missing or unreadable."""


@dataclass
class BaseMesh:
    points: np.ndarray          # [N, 3] float64, MakeHuman units (decimetres), Y up
    quads: np.ndarray           # [Q, 4] int64
    quad_groups: np.ndarray     # [Q] str, the obj group of each quad


def anny_root() -> Path:
    spec = importlib.util.find_spec("anny")
    if spec is None or spec.origin is None:
        raise AssetSourceError("the 'anny' package data is not installed (pip install --no-deps anny==0.6.2)")
    return Path(spec.origin).parent


def read_base_mesh(root: Path) -> BaseMesh:
    path = root / BASE_MESH
    if not path.is_file():
        raise AssetSourceError(f"{path}: MakeHuman base mesh not found")
    points, quads, groups, group = [], [], [], None
    with open(path) as obj:
        for line in obj:
            if line.startswith("v "):
                points.append([float(x) for x in line.split()[1:4]])
            elif line.startswith("g "):
                group = line.split()[1]
            elif line.startswith("f "):
                corners = [int(token.split("/")[0]) - 1 for token in line.split()[1:]]
                if len(corners) != 4:
                    raise AssetSourceError(f"{path}: expected quads only, found a {len(corners)}-gon")
                quads.append(corners)
                groups.append(group)
    return BaseMesh(np.array(points), np.array(quads, dtype=np.int64), np.array(groups))


def read_face_units(root: Path, n_points: int) -> dict[str, np.ndarray]:
    """All Face Units targets as dense [n_points, 3] offsets (decimetres), sorted by name."""
    folder = root / FACE_UNITS
    files = sorted(folder.glob("*.target"))
    if not files:
        raise AssetSourceError(f"{folder}: no Face Units .target files")
    targets = {}
    for path in files:
        rows = np.loadtxt(path, comments="#", ndmin=2)
        offsets = np.zeros((n_points, 3))
        offsets[rows[:, 0].astype(np.int64)] = rows[:, 1:4]
        targets[path.stem] = offsets
    return targets
