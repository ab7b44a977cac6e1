"""The cheap encoder: Whisper's 80-bin log-mel resampled to the model frame rate (fast tests, baselines)."""
from __future__ import annotations

import numpy as np
import torch

from difface_usd.audio_io import resample
from difface_usd.engine.audio.features import (WHISPER_HOP, WHISPER_N_MELS, WHISPER_SR, resample_to_frames,
                                               whisper_log_mel)


class LogMelEncoder:
    name = "logmel"
    feature_dim = WHISPER_N_MELS

    def encode(self, samples: np.ndarray, sample_rate: int, n_frames: int) -> torch.Tensor:
        x16 = resample(samples, sample_rate, WHISPER_SR)
        mel = torch.from_numpy(whisper_log_mel(x16).T.copy())          # [T, 80] at 100 Hz
        duration = len(samples) / sample_rate
        return resample_to_frames(mel, WHISPER_SR / WHISPER_HOP, duration, n_frames)

    def config(self) -> dict:
        return {}
