"""Where the data the package ships lives: the one source for every reader (no torch, no pxr)."""
from __future__ import annotations

from pathlib import Path

DATA_DIR = Path(__file__).resolve().parent / "data"
SHIPPED_MODELS = DATA_DIR / "models"              # face.* and head.*: the default models
DEFAULT_HEAD_PATH = DATA_DIR / "default_head.npz"
DEMO_AUDIO = DATA_DIR / "demo" / "line.wav"        # the line `difface demo` speaks
