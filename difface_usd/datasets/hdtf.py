"""HDTF head-pose tracks in the layout of the official 3DiFACE release: ``wav/<seq>.wav`` (16 kHz)
and ``metrical_tracker_dict/<seq>.pkl``, a dict with ``global_pose`` ([F, 3] axis-angle radians at
30 fps) and optionally ``vertice`` ([F, 15069]); ``templates.pkl`` (seq -> [5023, 3]) is optional.

Each sequence is its own subject. Splits follow the release's data config: sequences sorted by
name, test = [0, 32), val = [32, 40), train = [40, 350).
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from difface_usd.audio_io import load_audio
from difface_usd.datasets.base import Clip
from difface_usd.datasets.files import as_points, load_pickle
from difface_usd.errors import DatasetError

TRACKS = "metrical_tracker_dict"
FPS = 30.0
RANGES = {"test": (0, 32), "val": (32, 40), "train": (40, 350)}
SPLITS = ("train", "val", "test", "all")


def is_hdtf(root: Path) -> bool:
    return (root / TRACKS).is_dir() and (root / "wav").is_dir()


class HdtfPose:
    """Lazy loader of HDTF tracker dicts; ``dataset[i]`` reads one sequence."""

    def __init__(self, root: str | Path, split: str = "all", ranges: dict | None = None):
        self.root = Path(root)
        if split not in SPLITS:
            raise DatasetError(f"{self.root}: unknown split {split!r} (use one of {', '.join(SPLITS)})")
        if not is_hdtf(self.root):
            raise DatasetError(f"{self.root}: not an HDTF folder (need {TRACKS}/ and wav/)")
        names = sorted(p.stem for p in (self.root / TRACKS).glob("*.pkl"))
        if split != "all":
            lo, hi = (ranges or RANGES)[split]
            names = names[lo:hi]
        self._names = names
        self.split = split
        self.subjects = list(names)
        templates = self.root / "templates.pkl"
        self._templates = load_pickle(templates) if templates.is_file() else {}

    def __len__(self) -> int:
        return len(self._names)

    def __getitem__(self, index: int) -> Clip:
        name = self._names[index]
        pkl = self.root / TRACKS / f"{name}.pkl"
        track = load_pickle(pkl)
        if not isinstance(track, dict) or "global_pose" not in track:
            raise DatasetError(f"{pkl}: expected a dict with 'global_pose' [F, 3]")
        pose = np.asarray(track["global_pose"])
        if pose.ndim != 2 or pose.shape[1] != 3 or not np.issubdtype(pose.dtype, np.floating):
            raise DatasetError(f"{pkl}: 'global_pose' must be a float [F, 3] axis-angle array, got {pose.shape}")
        vertices = as_points(track["vertice"], f"{pkl}['vertice']") if "vertice" in track else None
        if vertices is not None and vertices.shape[0] != pose.shape[0]:
            raise DatasetError(f"{pkl}: {vertices.shape[0]} vertex frames but {pose.shape[0]} pose frames")
        template = (as_points(self._templates[name], f"{self.root / 'templates.pkl'}[{name}]")
                    if name in self._templates else None)
        wav = self.root / "wav" / f"{name}.wav"
        audio, sr = load_audio(wav)
        return Clip(id=name, subject=name, fps=FPS, audio=audio, sample_rate=sr, vertices=vertices,
                    template=template, head=pose.astype(np.float32),
                    meta={"dataset": "hdtf", "wav": str(wav), "track": str(pkl)})
