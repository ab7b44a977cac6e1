"""Checkpoints: a ``.safetensors`` file of tensors plus a ``.json`` config with the same stem.

Never pickles. Both files are written to temporaries in the destination folder and renamed, the
JSON last, so a reader never sees a half-written model.

The JSON carries ``format_version``. A reader upgrades an older config step by step through
``UPGRADES`` (version -> function returning the next version's config, as OpenTimelineIO does for
its schemas), then checks every setting it builds from (``check_config``): the model from
``architecture``, the noise schedule from ``diffusion``, the sampler defaults from ``defaults``.
The tensors are never rewritten, so an upgraded checkpoint loads bit-identically.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
from pathlib import Path
from typing import Callable

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file

from difface_usd.atomic import replacing, write_text
from difface_usd.errors import ModelError

from .diffusion import SCHEDULERS, NoiseSchedule
from .models import Denoiser, build_model

FORMAT = "difface-model"
FORMAT_VERSION = 2
MODEL_PREFIX = "model."     # the denoiser's own tensors; other names are extras (template, bounds)
PARTS = ("face", "head")
# The sections sampling reads from a config (besides part and fps): checked on load, so a
# hand-edited JSON fails with one line naming it rather than a KeyError deep in sampling.
CONFIG_SECTIONS = ("architecture", "audio_encoder", "normalisation", "defaults", "diffusion")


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


def model_tensors(model: Denoiser) -> dict[str, torch.Tensor]:
    """The denoiser's state dict under ``MODEL_PREFIX`` (as checkpoints and train states store it)."""
    return {MODEL_PREFIX + k: v for k, v in model.state_dict().items()}


def model_state(tensors: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """The inverse of ``model_tensors``: the state dict found among a file's tensors."""
    return {k.removeprefix(MODEL_PREFIX): v for k, v in tensors.items() if k.startswith(MODEL_PREFIX)}


def save_model(path: str | os.PathLike, model: Denoiser, config: dict,
               extra: dict[str, torch.Tensor] | None = None) -> tuple[Path, Path]:
    """Save a denoiser; ``config`` must not hold ``architecture`` (taken from the model)."""
    tensors = model_tensors(model)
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
    if missing or config.get("part") not in PARTS or not _positive(config.get("fps")):
        what = f"lacks {missing[0]}" if missing else f"has part {config.get('part')!r}, fps {config.get('fps')!r}"
        raise ModelError(f"{paths_for(path)[1]}: config {what}; not a usable {FORMAT} sampling config")


def load_model(path: str | os.PathLike) -> tuple[Denoiser, dict, dict[str, torch.Tensor]]:
    """Load a denoiser: ``(model in eval mode, config (upgraded and checked), non-model tensors)``."""
    st_path, json_path = paths_for(path)
    tensors, config = load_tensors(path)
    config = check_config(upgrade_config(config, st_path), st_path)
    try:
        model = build_model(config["architecture"])
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise ModelError(f"{json_path}: cannot build the architecture it describes ({_one_line(exc)})") from None
    state = model_state(tensors)
    _check_state(st_path, json_path, model.state_dict(), state)
    model.load_state_dict(state, strict=True)
    extra = {k: v for k, v in tensors.items() if not k.startswith(MODEL_PREFIX)}
    return model.eval(), config, extra


# ---------------------------------------------------------------------------------------------
# format versions

def _v1_to_v2(config: dict, path: Path) -> dict:
    """v1 stored the face's vertex count twice: at the top level and in ``architecture``."""
    config = dict(config)
    top = config.pop("n_vertices", None)
    inside = config.get("architecture", {}).get("n_vertices")
    if top is not None and top != inside:
        raise ModelError(f"{path}: n_vertices {top} disagrees with its architecture's {inside}")
    return {**config, "format_version": 2}


UPGRADES: dict[int, Callable[[dict, Path], dict]] = {1: _v1_to_v2}


def upgrade_config(config: dict, path: Path) -> dict:
    """The config of any known format version, brought to ``FORMAT_VERSION``."""
    version = config.get("format_version") if isinstance(config, dict) else None
    if not isinstance(config, dict) or config.get("format") != FORMAT or not isinstance(version, int) or not 1 <= version <= FORMAT_VERSION:
        raise ModelError(f"{path} is not a {FORMAT} checkpoint of version 1 to {FORMAT_VERSION} "
                         f"(format {config.get('format')!r}, version {version!r})")
    while version < FORMAT_VERSION:
        config = UPGRADES[version](config, path)
        version = config["format_version"]
    return config


def check_config(config: dict, path: Path) -> dict:
    """Refuse settings this code cannot honour (each is what a model, schedule or sampler is built
    from); keys a config does not carry are left to the caller that needs them."""
    arch = config.get("architecture")
    if not isinstance(arch, dict) or arch.get("kind") not in PARTS:
        raise ModelError(f"{path}: architecture.kind must be one of {', '.join(PARTS)}, got {arch!r}")
    if "part" in config and config["part"] != arch["kind"]:
        raise ModelError(f"{path}: part {config['part']!r} but a {arch['kind']} architecture")
    if "fps" in config and not _positive(config["fps"]):
        raise ModelError(f"{path}: fps must be a positive number, got {config['fps']!r}")
    if "diffusion" in config:
        try:
            n_steps = NoiseSchedule.from_config(config["diffusion"]).n_steps
        except (TypeError, ValueError) as exc:
            raise ModelError(f"{path}: diffusion {exc}") from None
        _check_defaults(config.get("defaults", {}), n_steps, path)
    if "audio_encoder" in config:
        _check_audio_encoder(config["audio_encoder"], path)
    return config


def _check_audio_encoder(encoder, path: Path) -> None:
    """Build the encoder the config names from its settings (cheap: weights load on first use),
    so a window, hop or name no encoder accepts is refused with the checkpoint, not mid-call."""
    from .audio import get_encoder

    try:
        get_encoder(encoder["name"], **encoder.get("config", {}))
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise ModelError(f"{path}: audio_encoder {encoder!r} is refused: {_one_line(exc)}") from None


def _check_defaults(defaults: dict, n_steps: int, path: Path) -> None:
    if "sampler" in defaults and defaults["sampler"] not in SCHEDULERS:
        raise ModelError(f"{path}: defaults.sampler {defaults['sampler']!r} is not one of {', '.join(SCHEDULERS)}")
    steps = defaults.get("steps", 1)
    if not (isinstance(steps, int) and 1 <= steps <= n_steps):
        raise ModelError(f"{path}: defaults.steps {steps!r} outside 1..{n_steps}")
    guidance = defaults.get("guidance", 0.0)
    if not (isinstance(guidance, (int, float)) and math.isfinite(guidance)):
        raise ModelError(f"{path}: defaults.guidance must be a finite number, got {guidance!r}")


def _positive(value) -> bool:
    return isinstance(value, (int, float)) and math.isfinite(value) and value > 0
