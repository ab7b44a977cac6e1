"""The audio-encoder interface. Encoders are frozen feature extractors run once per clip.

The trainable projection to the model width lives in the face model, not here, so one cached
feature array serves every sampling step, every sample and both the face and the head model.
"""
from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import torch


@runtime_checkable
class AudioEncoder(Protocol):
    name: str          # registry name, written into checkpoints ("whisper-tiny.en", "wav2vec2", "logmel")
    feature_dim: int   # channels of the features it returns

    def encode(self, samples: np.ndarray, sample_rate: int, n_frames: int) -> torch.Tensor:
        """Features for mono float32 ``samples`` resampled onto ``n_frames`` model frames.

        Returns a float32 tensor ``[n_frames, feature_dim]`` (no grad). Deterministic.
        """
        ...

    def config(self) -> dict:
        """JSON-serialisable settings needed to rebuild this encoder (stored in checkpoints)."""
        ...
