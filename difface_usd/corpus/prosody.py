"""Prosody at the motion frame rate: loudness and pitch tracks that drive head and brows."""
from __future__ import annotations

import numpy as np


def _frames(audio: np.ndarray, sr: int, n_frames: int, fps: float, window_s: float) -> np.ndarray:
    """[n_frames, window] audio windows centred on each frame time (zero padded at the edges)."""
    win = int(round(window_s * sr))
    centres = np.round(np.arange(n_frames) / fps * sr).astype(np.int64)
    padded = np.pad(audio.astype(np.float64), (win, win))
    idx = centres[:, None] + np.arange(win)[None, :] + win - win // 2
    return padded[np.clip(idx, 0, len(padded) - 1)]


def loudness_db(audio: np.ndarray, sr: int, n_frames: int, fps: float) -> np.ndarray:
    frames = _frames(audio, sr, n_frames, fps, 0.04)
    return 10 * np.log10(np.mean(frames ** 2, axis=1) + 1e-10)


def pitch_hz(audio: np.ndarray, sr: int, n_frames: int, fps: float,
             fmin: float = 70.0, fmax: float = 400.0) -> np.ndarray:
    """Autocorrelation pitch per frame; 0 where unvoiced (normalised peak below 0.5)."""
    frames = _frames(audio, sr, n_frames, fps, 0.04)
    frames = (frames - frames.mean(axis=1, keepdims=True)) * np.hanning(frames.shape[1])
    spectrum = np.fft.rfft(frames, n=2 * frames.shape[1], axis=1)
    ac = np.fft.irfft(np.abs(spectrum) ** 2, axis=1)[:, : frames.shape[1]]
    lo, hi = int(sr / fmax), min(int(sr / fmin), frames.shape[1] - 1)
    energy = ac[:, :1] + 1e-12
    lag = lo + np.argmax(ac[:, lo:hi], axis=1)
    strength = ac[np.arange(len(ac)), lag] / energy[:, 0]
    f0 = sr / lag
    return np.where(strength > 0.5, f0, 0.0)


def zscore(values: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    ref = values[mask] if mask is not None and mask.any() else values
    spread = ref.std()
    return (values - ref.mean()) / (spread if spread > 1e-9 else 1.0)
