"""The USD side of difface (pxr + numpy, never torch).

Importing this package registers the difface schema plugin before anything can touch the schema
registry: ``Plug.Registry().RegisterPlugins`` fails silently once ``Usd.SchemaRegistry()`` or the
first ``DefinePrim`` has run in the process, so registration must come first.
"""
from __future__ import annotations

import warnings

from pxr import Plug

from difface_usd_schemas import PLUGIN_DIR

Plug.Registry().RegisterPlugins(str(PLUGIN_DIR))

from difface_usd.stage.names import EDIT_API, FACE_API, HEAD_API  # noqa: E402

__all__ = ["EDIT_API", "FACE_API", "HEAD_API", "LATE_REGISTRATION", "PLUGIN_DIR", "schemas_registered"]

LATE_REGISTRATION = ("the difface schemas are not registered: this process used the USD schema registry before "
                     "importing difface_usd.stage; import it first, or launch with the environment of `difface env`")


def schemas_registered() -> bool:
    """True when the difface API schemas are known to this process's schema registry."""
    from pxr import Usd

    return Usd.SchemaRegistry().FindAppliedAPIPrimDefinition(FACE_API) is not None


if not schemas_registered():
    warnings.warn(LATE_REGISTRATION, RuntimeWarning, stacklevel=2)
