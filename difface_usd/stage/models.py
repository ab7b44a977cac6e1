"""What the stage side needs to know about a model without loading it (no torch): its JSON config."""
from __future__ import annotations

import json
from pathlib import Path

from difface_usd.errors import ModelError
from difface_usd.shipped import SHIPPED_MODELS


def face_config(model: str | None) -> dict | None:
    """The face model's JSON config (``architecture.n_vertices``, ``fps``, ...) for a model folder
    or checkpoint, as written (not upgraded: the keys read here are the same in every version).

    None when the source holds no face model (a head-only checkpoint).
    """
    path = Path(model) if model else SHIPPED_MODELS
    candidates = [path / "face.json"] if path.is_dir() else [path.with_suffix(".json")]
    for config_path in candidates:
        if config_path.is_file():
            try:
                config = json.loads(config_path.read_text())
            except (OSError, ValueError) as exc:
                raise ModelError(f"{config_path}: unreadable model config ({exc})") from None
            return config if config.get("part") == "face" else None
    if not path.exists():
        raise ModelError(f"{path}: model not found")
    return None
