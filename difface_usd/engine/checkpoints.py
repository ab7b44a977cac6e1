"""Checkpoints: a ``.safetensors`` file of tensors plus a ``.json`` config with the same stem.

Never pickles. Both files are written to temporaries in the destination folder and renamed, the
JSON last, so a reader never sees a half-written model.
"""
from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from difface_usd.atomic import replacing, write_text
from difface_usd.errors import ModelError

from .models import Denoiser, build_model

FORMAT = "difface-model"
FORMAT_VERSION = 1


def sha256_file(path: str | os.PathLike) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def sha256_array(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a, dtype=np.float32).tobytes()).hexdigest()


def paths_for(path: str | os.PathLike) -> tuple[Path, Path]:
    """``(x.safetensors, x.json)`` for ``x``, ``x.safetensors`` or ``x.json``."""
    p = Path(path)
    stem = p.with_suffix("") if p.suffix in (".safetensors", ".json") else p
    return stem.with_name(stem.name + ".safetensors"), stem.with_name(stem.name + ".json")


def save_tensors(path: Path, tensors: dict[str, torch.Tensor], config: dict) -> None:
    """Write ``path.safetensors`` then ``path.json`` atomically."""
    st_path, json_path = paths_for(path)
    tensors = {k: v.detach().contiguous().cpu() for k, v in tensors.items()}
    with replacing(st_path, make_parents=True) as tmp:
        save_file(tensors, str(tmp))
    write_text(json_path, json.dumps(config, indent=2, sort_keys=True) + "\n")


def load_tensors(path: str | os.PathLike) -> tuple[dict[str, torch.Tensor], dict]:
    st_path, json_path = paths_for(path)
    for p in (st_path, json_path):
        if not p.is_file():
            raise ModelError(f"model file not found: {p}")
    try:
        config = json.loads(json_path.read_text())
    except (OSError, ValueError) as exc:
        raise ModelError(f"cannot read model config {json_path}: {exc}") from exc
    try:
        tensors = load_file(st_path)
    except (OSError, SafetensorError, ValueError) as exc:
        raise ModelError(f"cannot read model weights {st_path}: {exc}") from exc
    return tensors, config


def save_model(path: str | os.PathLike, model: Denoiser, config: dict,
               extra: dict[str, torch.Tensor] | None = None) -> tuple[Path, Path]:
    """Save a denoiser; ``config`` must not hold ``architecture`` (taken from the model)."""
    tensors = {f"model.{k}": v for k, v in model.state_dict().items()}
    tensors.update(extra or {})
    full = {"format": FORMAT, "format_version": FORMAT_VERSION, "architecture": model.architecture(), **config}
    save_tensors(Path(path), tensors, full)
    return paths_for(path)


def load_model(path: str | os.PathLike) -> tuple[Denoiser, dict, dict[str, torch.Tensor]]:
    """Load a denoiser: ``(model in eval mode, config, non-model tensors)``."""
    st_path, _ = paths_for(path)
    tensors, config = load_tensors(path)
    if config.get("format") != FORMAT or config.get("format_version") != FORMAT_VERSION:
        raise ModelError(f"{st_path} is not a {FORMAT} v{FORMAT_VERSION} checkpoint")
    try:
        model = build_model(config["architecture"])
        state = {k[len("model."):]: v for k, v in tensors.items() if k.startswith("model.")}
        model.load_state_dict(state, strict=True)
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise ModelError(f"{st_path} does not match its architecture: {exc}") from exc
    extra = {k: v for k, v in tensors.items() if not k.startswith("model.")}
    return model.eval(), config, extra
