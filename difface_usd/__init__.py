"""difface-usd: 3DiFACE facial animation as USD layers.

The package imports neither torch nor pxr at import time: the engine (``difface_usd.engine``,
torch) and the stage side (``difface_usd.stage``, pxr) are loaded on first use.
"""
from __future__ import annotations

__version__ = "0.1.0"


def synthesize(audio, **kwargs):
    """Generate face and head animation for ``audio``. See ``difface_usd.engine.api.synthesize``."""
    from difface_usd.engine.api import synthesize as _synthesize

    return _synthesize(audio, **kwargs)


def synthesize_many(lines, **kwargs):
    """Synthesize many ``Line`` requests in batched denoising loops. See ``difface_usd.engine.api``."""
    from difface_usd.engine.api import synthesize_many as _synthesize_many

    return _synthesize_many(lines, **kwargs)
