"""Audio augmentation: additive noise at a target SNR, gain, and small sox tempo/pitch changes.

Tempo changes move every phone; ``apply`` rescales the phone times by the true length ratio so
the timeline stays on the audio.
"""
from __future__ import annotations

import subprocess
import tempfile
from pathlib import Path

import numpy as np
import soundfile as sf

from difface_usd.corpus.tts import Phone, TTSError

CHOICES = (  # (kind, probability) for training clips; val/test stay clean
    ("none", 0.40), ("noise36", 0.15), ("noise24", 0.15), ("gain", 0.10), ("tempo", 0.10), ("pitch", 0.10),
)


def add_noise(audio: np.ndarray, snr_db: float, rng: np.random.Generator) -> np.ndarray:
    """White noise at ``snr_db`` below the speech power (measured on the louder half of the samples)."""
    power = np.mean(np.sort(audio.astype(np.float64) ** 2)[len(audio) // 2:])
    noise = rng.normal(0.0, np.sqrt(power / 10 ** (snr_db / 10)), len(audio))
    return (audio + noise).astype(np.float32)


def sox(audio: np.ndarray, sr: int, effects: list[str]) -> np.ndarray:
    """Run sox effects on float32 audio (no dither, so the result is repeatable)."""
    with tempfile.TemporaryDirectory() as tmp:
        src, dst = Path(tmp) / "in.wav", Path(tmp) / "out.wav"
        sf.write(src, audio, sr, subtype="FLOAT")
        try:
            done = subprocess.run(["sox", "-D", "-V1", str(src), "-e", "floating-point", "-b", "32", str(dst), *effects],
                                  capture_output=True, text=True, timeout=120)
        except FileNotFoundError as exc:
            raise TTSError("sox: not installed (needed for tempo/pitch augmentation)") from exc
        if done.returncode != 0:
            raise TTSError(f"sox {' '.join(effects)} failed: {done.stderr.strip()[:300]}")
        out, _ = sf.read(dst, dtype="float32")
    return out


def choose(rng: np.random.Generator) -> dict:
    kinds, probs = zip(*CHOICES)
    kind = str(rng.choice(kinds, p=probs))
    spec = {"kind": kind}
    if kind == "gain":
        spec["db"] = round(float(rng.uniform(-9.0, 4.0)), 2)
    elif kind == "tempo":
        spec["factor"] = round(float(rng.uniform(0.92, 1.08)), 3)
    elif kind == "pitch":
        spec["cents"] = round(float(rng.uniform(-150, 150)), 1)
    elif kind.startswith("noise"):
        spec["snr_db"] = float(kind[5:])
    return spec


def apply_timing(audio: np.ndarray, sr: int, phones: list[Phone], spec: dict) -> tuple[np.ndarray, list[Phone]]:
    """The part of an augmentation that changes time or timbre (motion is generated after this)."""
    if spec["kind"] == "tempo":
        out = sox(audio, sr, ["tempo", "-s", f"{spec['factor']:.3f}"])
        ratio = len(out) / len(audio)
        return out, [(p, s * ratio, e * ratio) for p, s, e in phones]
    if spec["kind"] == "pitch":
        out = sox(audio, sr, ["pitch", f"{spec['cents']:.1f}"])
        return out[: len(audio)] if len(out) >= len(audio) else np.pad(out, (0, len(audio) - len(out))), phones
    return audio, phones


def apply_level(audio: np.ndarray, spec: dict, rng: np.random.Generator) -> np.ndarray:
    """The part that only changes level or adds noise (applied last, on top of the final timing)."""
    if spec["kind"] == "gain":
        audio = audio * np.float32(10 ** (spec["db"] / 20))
    elif spec["kind"].startswith("noise"):
        audio = add_noise(audio, spec["snr_db"], rng)
    peak = float(np.abs(audio).max()) if len(audio) else 0.0
    return (audio * (0.99 / peak) if peak > 0.99 else audio).astype(np.float32)
