"""Shared building blocks of the encoders: Whisper log-mel, time resampling, windowed encoding.

Time convention: a feature sequence at ``rate`` Hz has feature ``j`` at ``j / rate`` seconds
(centred STFT frames; Whisper's stride-2 conv keeps that alignment), and model frame ``i`` of an
``n_frames`` clip of ``duration`` seconds sits at ``i * duration / n_frames`` seconds — the stage's
frame instants when ``n_frames = round(duration * fps)``.
"""
from __future__ import annotations

from functools import lru_cache

import numpy as np
import torch

WHISPER_SR = 16000
WHISPER_N_FFT = 400
WHISPER_HOP = 160          # 10 ms mel frames, 100 Hz
WHISPER_N_MELS = 80


def _hz_to_mel_slaney(hz: np.ndarray) -> np.ndarray:
    hz = np.asarray(hz, dtype=np.float64)
    f_sp, min_log_hz = 200.0 / 3.0, 1000.0
    min_log_mel, logstep = min_log_hz / f_sp, np.log(6.4) / 27.0
    return np.where(hz >= min_log_hz, min_log_mel + np.log(np.maximum(hz, 1e-12) / min_log_hz) / logstep,
                    hz / f_sp)


def _mel_to_hz_slaney(mel: np.ndarray) -> np.ndarray:
    mel = np.asarray(mel, dtype=np.float64)
    f_sp, min_log_hz = 200.0 / 3.0, 1000.0
    min_log_mel, logstep = min_log_hz / f_sp, np.log(6.4) / 27.0
    return np.where(mel >= min_log_mel, min_log_hz * np.exp(logstep * (mel - min_log_mel)), mel * f_sp)


@lru_cache(maxsize=8)
def mel_filterbank(sample_rate: int = WHISPER_SR, n_fft: int = WHISPER_N_FFT,
                   n_mels: int = WHISPER_N_MELS) -> np.ndarray:
    """Slaney-scale, Slaney-normalised triangular filters ``[n_mels, n_fft // 2 + 1]`` (librosa's default,
    which Whisper's ``mel_filters.npz`` was made with)."""
    fft_hz = np.linspace(0.0, sample_rate / 2.0, n_fft // 2 + 1)
    mel_pts = np.linspace(_hz_to_mel_slaney(0.0), _hz_to_mel_slaney(sample_rate / 2.0), n_mels + 2)
    hz_pts = _mel_to_hz_slaney(mel_pts)
    ramps = hz_pts[:, None] - fft_hz[None, :]
    widths = np.diff(hz_pts)
    lower = -ramps[:-2] / widths[:-1, None]
    upper = ramps[2:] / widths[1:, None]
    weights = np.maximum(0.0, np.minimum(lower, upper))
    weights *= (2.0 / (hz_pts[2:] - hz_pts[:-2]))[:, None]
    weights.setflags(write=False)
    return weights


def whisper_log_mel(samples_16k: np.ndarray, pad_to: int | None = None) -> np.ndarray:
    """Whisper's normalised log-mel ``[80, T]`` at 100 Hz for 16 kHz float32 audio.

    Periodic Hann window, centred reflect-padded STFT, power spectrum, ``log10``, dynamic range
    clamped to 8 (i.e. 80 dB) below the clip's maximum, then ``(x + 4) / 4``. ``pad_to`` appends
    zeros up to that many samples first (Whisper pads every input to 30 s).
    """
    x = np.asarray(samples_16k, dtype=np.float32)
    if pad_to is not None and x.shape[0] < pad_to:
        x = np.pad(x, (0, pad_to - x.shape[0]))
    n_frames = x.shape[0] // WHISPER_HOP
    padded = np.pad(x, (WHISPER_N_FFT // 2, WHISPER_N_FFT // 2), mode="reflect")
    frames = np.lib.stride_tricks.sliding_window_view(padded, WHISPER_N_FFT)[::WHISPER_HOP][:n_frames]
    window = np.hanning(WHISPER_N_FFT + 1)[:-1].astype(np.float32)
    power = np.abs(np.fft.rfft(frames * window, axis=-1)) ** 2
    mel = mel_filterbank() @ power.T
    log_spec = np.log10(np.maximum(mel, 1e-10))
    log_spec = np.maximum(log_spec, log_spec.max() - 8.0)
    return ((log_spec + 4.0) / 4.0).astype(np.float32)


def resample_to_frames(features: torch.Tensor, rate: float, duration: float, n_frames: int,
                       offset: float = 0.0) -> torch.Tensor:
    """Linearly interpolate ``[T, C]`` features at ``rate`` Hz (feature ``j`` at ``offset + j / rate``
    seconds) onto ``n_frames`` model frames. Times outside the features hold the end values."""
    if n_frames <= 0:
        return features.new_zeros((0, features.shape[1]))
    pos = (torch.arange(n_frames, dtype=torch.float64) * (duration / n_frames) - offset) * rate
    pos = pos.clamp(0.0, features.shape[0] - 1)
    i0 = pos.floor().long()
    i1 = (i0 + 1).clamp(max=features.shape[0] - 1)
    w = (pos - i0.to(torch.float64)).to(features.dtype)[:, None]
    return features[i0] * (1.0 - w) + features[i1] * w


def plan_windows(total: int, window: int, hop: int) -> list[int]:
    """Start indices of windows of ``window`` steps every ``hop`` steps covering ``total`` steps.

    The last window is aligned to the end, so every window is full when ``total >= window``."""
    if total <= window:
        return [0]
    starts = list(range(0, total - window, hop))
    starts.append(total - window)
    return starts


def crossfade(chunks: list[torch.Tensor], starts: list[int], total: int, fade: int) -> torch.Tensor:
    """Blend overlapping ``[L, C]`` window outputs into ``[total, C]`` with linear cross-fades.

    Each window's weight ramps up over its first ``fade`` steps and down over its last ``fade``
    (not at the ends of the clip); weights are normalised, so any overlap ``>= fade`` is seamless.
    """
    if len(chunks) == 1:
        return chunks[0][:total]
    out = chunks[0].new_zeros((total, chunks[0].shape[1]))
    norm = chunks[0].new_zeros((total, 1))
    for k, (chunk, start) in enumerate(zip(chunks, starts)):
        length = chunk.shape[0]
        pos = torch.arange(length, dtype=chunk.dtype) + 0.5
        w = torch.ones(length, dtype=chunk.dtype)
        if k > 0:
            w = torch.minimum(w, pos / fade)
        if k < len(chunks) - 1:
            w = torch.minimum(w, (length - pos) / fade)
        out[start:start + length] += chunk * w[:, None]
        norm[start:start + length] += w[:, None]
    return out / norm
