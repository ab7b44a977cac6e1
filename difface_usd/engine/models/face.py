"""The face denoiser: predicts normalised per-vertex displacements from the template."""
from __future__ import annotations

from .blocks import Denoiser


class FaceDenoiser(Denoiser):
    """Input and output per frame: ``n_vertices * 3`` displacement values divided by ``scale``.

    ``n_styles = 0`` gives the generalized, style-free model.
    """

    kind = "face"

    def __init__(self, n_vertices: int, feature_dim: int, channels=(64, 128, 256), n_styles: int = 0):
        super().__init__(n_vertices * 3, n_vertices * 3, feature_dim, list(channels), n_styles, skips=False)
        self.n_vertices = n_vertices

    def architecture(self) -> dict:
        return {"kind": self.kind, "n_vertices": self.n_vertices, "feature_dim": self.feature_dim,
                "channels": self.channels, "n_styles": self.n_styles}
