"""The difface USD schema plugin (codeless): ``plugInfo.json`` + ``generatedSchema.usda``.

``PLUGIN_DIR`` is the folder to put on ``PXR_PLUGINPATH_NAME`` (DCCs, farm) or to hand to
``Plug.Registry().RegisterPlugins`` (``difface_usd.stage`` does that on import).
"""
from __future__ import annotations

from pathlib import Path

PLUGIN_DIR = Path(__file__).resolve().parent
SCHEMA_SOURCE = PLUGIN_DIR / "schema.usda"
