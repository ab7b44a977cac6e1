"""Deterministic speech-like audio for the audio tests and benchmarks/audio_encoders.py."""
from __future__ import annotations

import numpy as np


def babble(sr: int, seconds: float, seed: int = 0) -> np.ndarray:
    """120-250 ms harmonic bursts (pitch 90-220 Hz, 7 harmonics) separated by 30-150 ms gaps."""
    rng = np.random.default_rng(seed)
    out = np.zeros(int(sr * seconds), np.float32)
    pos = int(0.1 * sr)
    while pos < len(out):
        n = int(rng.uniform(0.12, 0.25) * sr)
        t = np.arange(min(n, len(out) - pos)) / sr
        f0 = rng.uniform(90, 220)
        burst = sum(np.sin(2 * np.pi * f0 * k * t) / k for k in range(1, 8))
        out[pos:pos + len(t)] = 0.2 * burst * np.hanning(len(t))
        pos += n + int(rng.uniform(0.03, 0.15) * sr)
    return out
