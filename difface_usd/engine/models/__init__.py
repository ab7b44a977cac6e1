"""Face and head denoisers and the blocks they share."""
from __future__ import annotations

from .blocks import Condition, Denoiser
from .face import FaceDenoiser
from .head import HeadDenoiser


def build_model(architecture: dict) -> Denoiser:
    """Rebuild a denoiser from the ``architecture`` dict stored in a checkpoint's JSON."""
    arch = dict(architecture)
    kind = arch.pop("kind")
    if kind == "face":
        return FaceDenoiser(**arch)
    if kind == "head":
        return HeadDenoiser(**arch)
    raise ValueError(f"unknown model kind {kind!r}")


__all__ = ["Condition", "Denoiser", "FaceDenoiser", "HeadDenoiser", "build_model"]
