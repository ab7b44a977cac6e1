"""Head rotation from prosody: nods on loudness accents, tilts with pitch, and a slow wander.

Returns axis-angle radians [F, 3] (x: nod, y: turn, z: tilt, Y up) at the motion frame rate.
"""
from __future__ import annotations

import numpy as np
from scipy.signal import butter, sosfiltfilt
from scipy.spatial.transform import Rotation

from difface_usd.corpus.style import SpeakingStyle


def _band(x: np.ndarray, fps: float, lo: float | None, hi: float) -> np.ndarray:
    if len(x) < 16:
        return x - x.mean()
    sos = butter(2, [lo, hi] if lo else hi, btype="bandpass" if lo else "lowpass", fs=fps, output="sos")
    return sosfiltfilt(sos, x, padlen=min(len(x) - 1, 3 * 6))


def _wander(n: int, fps: float, tau_s: float, rng: np.random.Generator) -> np.ndarray:
    """Ornstein-Uhlenbeck drift with unit stationary spread."""
    a = np.exp(-1.0 / (tau_s * fps))
    noise = rng.normal(0, np.sqrt(1 - a * a), n)
    out = np.empty(n)
    state = float(rng.normal())
    for i in range(n):
        state = a * state + noise[i]
        out[i] = state
    return out


def head_rotation(loud_z: np.ndarray, pitch_z: np.ndarray, voiced: np.ndarray, fps: float,
                  style: SpeakingStyle, rng: np.random.Generator) -> np.ndarray:
    n = len(loud_z)
    if n == 0:
        return np.zeros((0, 3), np.float32)
    accents = _band(np.clip(loud_z, -2, 3), fps, 0.4, 3.0)
    intonation = _band(np.where(voiced, pitch_z, 0.0), fps, None, 1.0)
    amp = style.head_amplitude
    drift = style.head_drift
    nod = -2.5 * amp * accents + 1.5 * drift * _wander(n, fps, 2.5, rng)
    turn = 3.0 * drift * _wander(n, fps, 3.5, rng) + 0.8 * amp * intonation
    tilt = 1.5 * amp * intonation + 1.2 * drift * _wander(n, fps, 3.0, rng)
    euler = np.stack([nod, turn, tilt], axis=1)
    euler = _band(euler.T, fps, None, 4.0).T if n >= 16 else euler
    return Rotation.from_euler("xyz", euler, degrees=True).as_rotvec().astype(np.float32)
