"""User-facing errors. Each one names the file or prim at fault; the CLI prints it and exits non-zero."""
from __future__ import annotations


class DiffaceError(Exception):
    """Base class: a problem the user can fix. Message must name the file or prim."""

    exit_code = 2


DifaceError = DiffaceError   # the first spelling (one "f"); kept so older imports still work


class AudioError(DiffaceError):
    """Audio missing, undecodable, silent or too short."""


class StageError(DiffaceError):
    """Stage fails to open, a prim is missing or carries an API on the wrong type."""


class TopologyError(DiffaceError):
    """Mesh topology or vertex count does not match the model."""


class EditError(DiffaceError):
    """Keyframes outside the shot, malformed edit ranges."""


class ModelError(DiffaceError):
    """Checkpoint missing, unreadable or incompatible."""


class OutputError(DiffaceError):
    """Output path unwritable or would overwrite a published layer."""


class DatasetError(DiffaceError):
    """Dataset folder, clip or pickle missing, malformed or unsafe."""


class BindingError(DiffaceError):
    """A character mesh cannot be bound (not a head, broken mesh, bad landmarks) or its binding does
    not belong to it."""
