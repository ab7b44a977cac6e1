"""Our synthetic speech-to-motion corpus (``difface corpus build``) behind the ``MotionDataset`` API.

Vertices are the default head posed by the stored blendshape weights:
``template + weights @ blendshapes``; the phone timeline is in ``clip.meta["phonemes"]``.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from difface_usd.assets import HeadAsset, default_head
from difface_usd.audio_io import load_audio
from difface_usd.corpus.format import read_clip_motion, read_manifest
from difface_usd.datasets.base import Clip
from difface_usd.errors import DatasetError

SPLITS = ("train", "val", "test", "unseen_voice", "all")


class CorpusDataset:
    """Lazy loader: ``dataset[i]`` reads one clip's WAV and motion npz and poses the head."""

    def __init__(self, root: str | Path, split: str = "all", head: HeadAsset | None = None,
                 load_audio: bool = True):
        self.root = Path(root)
        if split not in SPLITS:
            raise DatasetError(f"{self.root}: unknown split {split!r} (use one of {', '.join(SPLITS)})")
        self.manifest = read_manifest(self.root)
        self.split = split
        self.head = head or default_head()
        self.fps = float(self.manifest["fps"])
        self._load_audio = load_audio
        self._clips = [c for c in self.manifest["clips"] if split == "all" or c["split"] == split]
        self.subjects = sorted({c["actor"] for c in self._clips})
        self._basis = self.head.basis().reshape(len(self.head.blendshapes), -1)

    def __len__(self) -> int:
        return len(self._clips)

    def __getitem__(self, index: int) -> Clip:
        entry = self._clips[index]
        motion_path = self.root / entry["motion"]
        motion = read_clip_motion(motion_path)
        weights = motion["weights"]
        if weights.ndim != 2 or weights.shape[1] != self._basis.shape[0]:
            raise DatasetError(f"{motion_path}: weights have shape {weights.shape}, expected [F, {self._basis.shape[0]}]")
        vertices = (weights @ self._basis).reshape(len(weights), *self.head.points.shape) + self.head.points
        audio = sample_rate = None
        if self._load_audio:
            audio, sample_rate = load_audio(self.root / entry["audio"])
        return Clip(
            id=entry["id"], subject=entry["actor"], fps=float(motion["fps"]), audio=audio, sample_rate=sample_rate,
            vertices=vertices.astype(np.float32), template=np.array(self.head.points), head=motion["head"],
            meta={"dataset": "corpus", "split": entry["split"], "phonemes": motion["phones"],
                  "text": entry["text"], "sentence": entry["sentence"], "voice": entry["voice"],
                  "weights": weights, "augmentation": entry["augmentation"],
                  "wav": str(self.root / entry["audio"]), "motion": str(motion_path)},
        )


def open_corpus(path: str | Path, split: str = "all", **options) -> CorpusDataset:
    return CorpusDataset(path, split=split, **options)
