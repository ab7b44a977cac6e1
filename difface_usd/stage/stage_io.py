"""Opening stages with errors that name the file."""
from __future__ import annotations

import os

from pxr import Tf, Usd

from difface_usd.errors import StageError


def open_stage(path: str | os.PathLike) -> Usd.Stage:
    path = os.path.abspath(os.fspath(path))
    if not os.path.isfile(path):
        raise StageError(f"{path}: stage file not found")
    try:
        stage = Usd.Stage.Open(path)
    except Tf.ErrorException as exc:
        reason = str(exc).strip().splitlines()[-1].strip() if str(exc).strip() else "unknown error"
        raise StageError(f"{path}: cannot open stage ({reason})") from None
    if stage is None:
        raise StageError(f"{path}: cannot open stage")
    return stage
