"""Audio decoding, mono mix-down, resampling, hashing and validation.

numpy, soundfile and scipy only: the USD stage side (no torch) and the engine (no pxr) both use it.
Every problem a user can cause raises :class:`difface_usd.errors.AudioError` naming the file.
"""
from __future__ import annotations

import hashlib
import os
from math import gcd
from pathlib import Path

import numpy as np

from difface_usd.errors import AudioError

MIN_DURATION_S = 0.1     # shorter clips carry no usable speech and break the 20 ms encoders
SILENCE_DBFS = -60.0     # RMS below this counts as silence (digital zero included)


def rms_dbfs(samples: np.ndarray) -> float:
    """RMS level in dB relative to full scale (1.0); ``-inf`` for digital silence."""
    x = np.asarray(samples, dtype=np.float64)
    rms = float(np.sqrt(np.mean(np.square(x)))) if x.size else 0.0
    return 20.0 * np.log10(rms) if rms > 0.0 else float("-inf")


def check_audio(samples: np.ndarray, sample_rate: int, source: str = "<audio array>",
                *, min_duration: float = MIN_DURATION_S, silence_dbfs: float = SILENCE_DBFS) -> np.ndarray:
    """Validate decoded audio and return it as float32 mono; ``source`` names it in errors."""
    x = np.asarray(samples)
    if np.issubdtype(x.dtype, np.integer):       # PCM integers: scale to [-1, 1) like soundfile does
        x = x / float(-np.iinfo(x.dtype).min)
    if x.ndim == 2:
        x = x.mean(axis=1)
    if x.ndim != 1:
        raise AudioError(f"{source}: expected mono [N] or [N, channels] samples, got shape {x.shape}")
    if not isinstance(sample_rate, (int, np.integer)) or sample_rate <= 0:
        raise AudioError(f"{source}: invalid sample rate {sample_rate!r}")
    with np.errstate(over="ignore"):             # float64 beyond float32's range becomes inf: refused below
        x = x.astype(np.float32, copy=False)
    if not np.all(np.isfinite(x)):
        raise AudioError(f"{source}: audio contains NaN or infinite samples")
    duration = x.shape[0] / sample_rate
    if duration < min_duration:
        raise AudioError(f"{source}: audio is too short ({duration:.3f} s, need at least {min_duration} s)")
    level = rms_dbfs(x)
    if level < silence_dbfs:
        what = "digital silence" if level == float("-inf") else f"RMS {level:.1f} dBFS"
        raise AudioError(f"{source}: audio is silent ({what}, threshold {silence_dbfs:.0f} dBFS)")
    return x


def load_audio(path: str | os.PathLike, *, min_duration: float = MIN_DURATION_S,
               silence_dbfs: float = SILENCE_DBFS) -> tuple[np.ndarray, int]:
    """Decode any file libsndfile reads (WAV, FLAC, OGG, MP3, ...) to float32 mono and its rate.

    Multi-channel audio is mixed down by averaging the channels. The native sample rate is kept;
    call :func:`resample` for another one.
    """
    import soundfile

    path = Path(path)
    if not path.is_file():
        raise AudioError(f"{path}: audio file not found")
    try:
        data, sample_rate = soundfile.read(str(path), dtype="float32", always_2d=True)
    except (soundfile.LibsndfileError, RuntimeError, TypeError, ValueError) as exc:
        raise AudioError(f"{path}: cannot decode audio ({exc})") from exc
    samples = check_audio(data, int(sample_rate), str(path), min_duration=min_duration,
                          silence_dbfs=silence_dbfs)
    return samples, int(sample_rate)


def resample(samples: np.ndarray, sr_from: int, sr_to: int) -> np.ndarray:
    """Polyphase resampling (exact rational ratio, deterministic); returns float32.

    The output has ``ceil(len * sr_to / sr_from)`` samples.
    """
    x = np.asarray(samples, dtype=np.float32)
    if sr_from == sr_to:
        return x.copy()
    from scipy.signal import resample_poly

    g = gcd(int(sr_from), int(sr_to))
    return resample_poly(x, int(sr_to) // g, int(sr_from) // g).astype(np.float32)


def audio_sha256(samples: np.ndarray, sample_rate: int) -> str:
    """Hex sha256 of the sample rate and the float32 little-endian samples (provenance, cache keys)."""
    h = hashlib.sha256()
    h.update(int(sample_rate).to_bytes(8, "little"))
    h.update(np.ascontiguousarray(samples, dtype="<f4").tobytes())
    return h.hexdigest()


def n_model_frames(n_samples: int, sample_rate: int, fps: float) -> int:
    """Model frames for a clip: ``round(duration * fps)`` (the engine contract)."""
    return int(round(n_samples / sample_rate * fps))
