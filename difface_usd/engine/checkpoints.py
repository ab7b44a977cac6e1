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
# The sections sampling reads from a config (besides part and fps): checked on load, so a
# hand-edited JSON fails with one line naming it rather than a KeyError deep in sampling.
CONFIG_SECTIONS = ("architecture", "audio_encoder", "normalisation", "defaults", "diffusion")


def _positive(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and 0 < value < float("inf")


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


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


def _check_state(st_path: Path, json_path: Path, expected: dict, found: dict) -> None:
    """One line on the first tensor the weights and the config's architecture disagree on."""
    missing, unexpected = sorted(set(expected) - set(found)), sorted(set(found) - set(expected))
    if missing or unexpected:
        what = f"lacks tensor model.{missing[0]}" if missing else f"has unexpected tensor model.{unexpected[0]}"
        raise ModelError(f"{st_path}: {what} ({len(missing)} missing, {len(unexpected)} unexpected) for the "
                         f"architecture in {json_path.name}")
    for name, tensor in expected.items():
        if tuple(found[name].shape) != tuple(tensor.shape):
            raise ModelError(f"{st_path}: tensor model.{name} has shape {tuple(found[name].shape)}, the architecture "
                             f"in {json_path.name} expects {tuple(tensor.shape)}")
        if not torch.all(torch.isfinite(found[name])):
            raise ModelError(f"{st_path}: tensor model.{name} holds NaN or infinite weights")


def check_sampling_config(path: str | os.PathLike, config: dict) -> None:
    """Refuse a config that sampling cannot use (before any sampling), naming its JSON file."""
    missing = [key for key in CONFIG_SECTIONS if not isinstance(config.get(key), dict)]
    if missing or config.get("part") not in ("face", "head") or not _positive(config.get("fps")):
        what = f"lacks {missing[0]}" if missing else f"has part {config.get('part')!r}, fps {config.get('fps')!r}"
        raise ModelError(f"{paths_for(path)[1]}: config {what}; not a usable {FORMAT} sampling config")


def load_model(path: str | os.PathLike) -> tuple[Denoiser, dict, dict[str, torch.Tensor]]:
    """Load a denoiser: ``(model in eval mode, config, non-model tensors)``."""
    st_path, json_path = paths_for(path)
    tensors, config = load_tensors(path)
    if not isinstance(config, dict) or config.get("format") != FORMAT or config.get("format_version") != FORMAT_VERSION:
        raise ModelError(f"{st_path} is not a {FORMAT} v{FORMAT_VERSION} checkpoint")
    try:
        model = build_model(config["architecture"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise ModelError(f"{json_path}: cannot build the architecture it describes ({_one_line(exc)})") from None
    state = {k[len("model."):]: v for k, v in tensors.items() if k.startswith("model.")}
    _check_state(st_path, json_path, model.state_dict(), state)
    model.load_state_dict(state, strict=True)
    extra = {k: v for k, v in tensors.items() if not k.startswith("model.")}
    return model.eval(), config, extra
