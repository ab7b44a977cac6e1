"""Opening stages with errors that name the file."""
from __future__ import annotations

import os
import re

from pxr import Tf, Usd

from difface_usd.errors import StageError


def usd_reason(exc: Exception) -> str:
    """The first (root-cause) message of a USD error, without its C++ location, on one line.

    USD raises ``Error in 'Fn' at line N in file F : 'message'`` once per diagnostic; the first
    one says what is wrong (a parse error with line and column), the last only that opening failed.
    """
    messages = []
    for part in re.split(r"Error in '", str(exc)):
        _, sep, message = part.partition(" : '")
        if sep:
            messages.append(" ".join(message.strip().rstrip("'").split()))
    return messages[0] if messages else (" ".join(str(exc).split()) or "unknown error")


def open_stage(path: str | os.PathLike) -> Usd.Stage:
    path = os.path.abspath(os.fspath(path))
    if not os.path.isfile(path):
        raise StageError(f"{path}: stage file not found")
    try:
        stage = Usd.Stage.Open(path)
    except Tf.ErrorException as exc:
        raise StageError(f"{path}: cannot open stage ({usd_reason(exc)})") from None
    if stage is None:
        raise StageError(f"{path}: cannot open stage")
    return stage
