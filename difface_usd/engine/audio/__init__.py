"""Pluggable, frozen audio encoders, run once per clip and cached — never inside the sampling loop.

``get_encoder(name, **cfg)`` builds one from the registry (each encoder module is imported only
when asked for); ``encode_clip`` runs it through an in-memory LRU (512 MiB) and, when ``$DIFFACE_CACHE`` is
set, an on-disk safetensors cache keyed by encoder config, audio hash and frame count.
"""
from __future__ import annotations

import contextlib
import hashlib
import importlib
import json
import os
import threading
from collections import OrderedDict
from pathlib import Path

import numpy as np
import torch

from difface_usd.atomic import replacing
from difface_usd.errors import OutputError
from difface_usd.audio_io import audio_sha256
from difface_usd.engine.audio.base import AudioEncoder

DEFAULT_ENCODER = "whisper-tiny.en"

# registry name -> "module:class"; modules load lazily so `logmel` never pays for Whisper or transformers
_REGISTRY: dict[str, str] = {
    "whisper-tiny.en": "difface_usd.engine.audio.whisper:WhisperTinyEnEncoder",
    "wav2vec2": "difface_usd.engine.audio.wav2vec2:Wav2Vec2Encoder",
    "logmel": "difface_usd.engine.audio.logmel:LogMelEncoder",
}

# bounded by bytes, not entries: one 10-minute Whisper clip is 18000 x 384 floats (27 MB)
MEMORY_CACHE_BYTES = 512 * 2**20
_memory: OrderedDict[str, torch.Tensor] = OrderedDict()
_lock = threading.Lock()

__all__ = ["AudioEncoder", "DEFAULT_ENCODER", "available_encoders", "get_encoder", "encode_clip",
           "cache_key", "clip_config", "clear_memory_cache"]


def available_encoders() -> list[str]:
    return sorted(_REGISTRY)


def get_encoder(name: str = DEFAULT_ENCODER, **cfg) -> AudioEncoder:
    """Build the encoder registered as ``name`` with the settings ``cfg`` (as stored in checkpoints)."""
    if name not in _REGISTRY:
        raise ValueError(f"unknown audio encoder {name!r}; available: {', '.join(available_encoders())}")
    module_name, cls_name = _REGISTRY[name].split(":")
    cls = getattr(importlib.import_module(module_name), cls_name)
    return cls(**cfg)


def clip_config(encoder: AudioEncoder, n_samples: int, sample_rate: int) -> dict:
    """The settings one clip's features depend on: ``encoder.clip_config`` where the encoder has
    it (Whisper: a clip that fits one window does not depend on the hop), else its whole config.
    Encoders that agree here give the same features, so face and head share one encoding."""
    narrow = getattr(encoder, "clip_config", None)
    return narrow(n_samples, sample_rate) if narrow is not None else encoder.config()


def cache_key(encoder: AudioEncoder, audio_hash: str, n_frames: int, *, config: dict | None = None) -> str:
    """Cache key of one clip's features; ``config`` defaults to the encoder's whole config."""
    ident = json.dumps({"encoder": encoder.name, "config": encoder.config() if config is None else config,
                        "audio": audio_hash, "frames": int(n_frames)}, sort_keys=True)
    return hashlib.sha256(ident.encode()).hexdigest()


def clear_memory_cache() -> None:
    with _lock:
        _memory.clear()


def encode_clip(encoder: AudioEncoder, samples: np.ndarray, sample_rate: int, n_frames: int,
                *, cache_dir: str | os.PathLike | None = None) -> torch.Tensor:
    """``encoder.encode`` through the caches. Returns float32 ``[n_frames, feature_dim]``; treat it as
    read-only (the same tensor is handed to every caller of the same clip)."""
    key = cache_key(encoder, audio_sha256(samples, sample_rate), n_frames,
                    config=clip_config(encoder, len(samples), sample_rate))
    with _lock:
        if key in _memory:
            _memory.move_to_end(key)
            return _memory[key]
    if cache_dir is None and os.environ.get("DIFFACE_CACHE"):
        cache_dir = os.environ["DIFFACE_CACHE"]
    path = Path(cache_dir) / "audio_features" / f"{key}.safetensors" if cache_dir else None
    features = _read_disk(path) if path is not None else None
    if features is None:
        with torch.inference_mode():
            features = encoder.encode(np.asarray(samples, dtype=np.float32), int(sample_rate), int(n_frames))
        features = features.detach().to(torch.float32).contiguous()
        if path is not None:
            _write_disk(path, features, encoder)
    with _lock:
        _memory[key] = features
        while len(_memory) > 1 and sum(t.nbytes for t in _memory.values()) > MEMORY_CACHE_BYTES:
            _memory.popitem(last=False)
    return features


def _read_disk(path: Path) -> torch.Tensor | None:
    from safetensors import SafetensorError
    from safetensors.torch import load_file

    if not path.is_file():
        return None
    try:
        return load_file(str(path))["features"]
    except (SafetensorError, KeyError, OSError):
        return None     # a damaged cache entry is recomputed, never trusted


def _write_disk(path: Path, features: torch.Tensor, encoder: AudioEncoder) -> None:
    from safetensors.torch import save_file

    metadata = {"encoder": encoder.name, "config": json.dumps(encoder.config(), sort_keys=True)}
    # the cache is an optimisation: an unwritable cache folder must not fail synthesis
    with contextlib.suppress(OutputError, OSError), replacing(path, make_parents=True) as tmp:
        save_file({"features": features}, str(tmp), metadata=metadata)
