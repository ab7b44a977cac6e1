"""hydra_preview: a stage-reading preview renderer (not Storm: usd-core ships no Hydra).

It reads the composed stage with USD's own queries and draws it with VTK off-screen or with
a numpy rasterizer, writing EXR frames, sRGB proxies, a contact sheet and review movies.
Never imports torch. Entry point: `render(stage_path, out_dir, ...) -> RenderReport`.
"""
from __future__ import annotations

from .preview import RenderReport, render

__all__ = ["render", "RenderReport"]
