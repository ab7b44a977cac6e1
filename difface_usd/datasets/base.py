"""One small interface for every motion dataset (VOCASet, HDTF, our synthetic corpus)."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol, Sequence

import numpy as np


@dataclass
class Clip:
    """One take: audio plus the motion tracks a dataset has (either track may be absent)."""

    id: str
    subject: str
    fps: float
    audio: np.ndarray | None = None        # float32 mono
    sample_rate: int | None = None
    vertices: np.ndarray | None = None     # [F, V, 3] float32 absolute positions, metres
    template: np.ndarray | None = None     # [V, 3] float32 rest shape of this subject, metres
    head: np.ndarray | None = None         # [F, 3] float32 axis-angle, radians
    meta: dict = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        for track in (self.vertices, self.head):
            if track is not None:
                return int(track.shape[0])
        return 0


class MotionDataset(Protocol):
    """A sized, indexable collection of clips. Loading is lazy: ``dataset[i]`` reads one clip."""

    subjects: Sequence[str]

    def __len__(self) -> int: ...

    def __getitem__(self, index: int) -> Clip: ...
