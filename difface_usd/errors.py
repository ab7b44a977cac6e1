"""User-facing errors. Each one names the file or prim at fault; the CLI prints it and exits non-zero."""
from __future__ import annotations


class DifaceError(Exception):
    """Base class: a problem the user can fix. Message must name the file or prim."""

    exit_code = 2


class AudioError(DifaceError):
    """Audio missing, undecodable, silent or too short."""


class StageError(DifaceError):
    """Stage fails to open, a prim is missing or carries an API on the wrong type."""


class TopologyError(DifaceError):
    """Mesh topology or vertex count does not match the model."""


class EditError(DifaceError):
    """Keyframes outside the shot, malformed edit ranges."""


class ModelError(DifaceError):
    """Checkpoint missing, unreadable or incompatible."""


class OutputError(DifaceError):
    """Output path unwritable or would overwrite a published layer."""


class DatasetError(DifaceError):
    """Dataset folder, clip or pickle missing, malformed or unsafe."""


class BindingError(DifaceError):
    """A character mesh cannot be bound (not a head, broken mesh, bad landmarks) or its binding does
    not belong to it."""
