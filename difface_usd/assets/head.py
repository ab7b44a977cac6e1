"""The default head: loading the committed asset into a ``HeadAsset``."""
from __future__ import annotations

import functools
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from difface_usd.errors import DiffaceError
from difface_usd.shipped import DEFAULT_HEAD_PATH


class HeadAssetError(DiffaceError):
    """A head asset file is missing or malformed."""


@dataclass(frozen=True)
class HeadAsset:
    points: np.ndarray                      # [V, 3] float32 rest pose, metres, Y up
    faces: np.ndarray                       # [F, 3] int32 triangles
    blendshapes: dict[str, np.ndarray]      # ARKit name -> [V, 3] float32 offsets, metres
    regions: dict[str, np.ndarray]          # name -> int32 vertex ids
    pivot: np.ndarray                       # [3] float32 neck pivot for head rotation, metres
    sha256: str                             # of the .npz file's bytes
    source: dict = field(default_factory=dict)

    @property
    def blendshape_names(self) -> tuple[str, ...]:
        return tuple(self.blendshapes)

    def basis(self) -> np.ndarray:
        """Blendshape offsets stacked as [52, V, 3] in ``blendshape_names`` order."""
        return np.stack(list(self.blendshapes.values()))

    def pose(self, weights: np.ndarray) -> np.ndarray:
        """Vertices for blendshape weights [..., 52] (names order): points + weights @ offsets."""
        weights = np.asarray(weights, dtype=np.float32)
        flat = weights @ self.basis().reshape(len(self.blendshapes), -1)
        return self.points + flat.reshape(*weights.shape[:-1], *self.points.shape)


def load_head_asset(path: str | Path) -> HeadAsset:
    path = Path(path)
    try:
        data = path.read_bytes()
        archive = np.load(path, allow_pickle=False)
        arrays = {name: archive[name] for name in archive.files}
    except (OSError, ValueError) as exc:
        raise HeadAssetError(f"{path}: cannot read head asset ({exc})") from exc
    try:
        names = [str(n) for n in arrays["blendshape_names"]]
        shapes = arrays["blendshapes"]
        regions = {str(n): arrays[f"region_{n}"] for n in arrays["region_names"]}
        asset = HeadAsset(
            points=arrays["points"], faces=arrays["faces"],
            blendshapes={n: shapes[i] for i, n in enumerate(names)},
            regions=regions, pivot=arrays["pivot"],
            sha256=hashlib.sha256(data).hexdigest(),
            source=json.loads(str(arrays["source"])),
        )
    except KeyError as exc:
        raise HeadAssetError(f"{path}: head asset lacks {exc.args[0]!r}") from exc
    for array in (asset.points, asset.faces, asset.pivot, *asset.blendshapes.values(), *asset.regions.values()):
        array.setflags(write=False)
    return asset


@functools.cache
def default_head() -> HeadAsset:
    """The shipped CC0 head (cached: every caller shares one read-only copy)."""
    return load_head_asset(DEFAULT_HEAD_PATH)
