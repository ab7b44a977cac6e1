"""The head denoiser: guided motion diffusion over standardised axis-angle head rotation."""
from __future__ import annotations

import torch

from .blocks import Denoiser


class HeadDenoiser(Denoiser):
    """Per frame: 3 standardised axis-angle channels plus a 0/1 flag channel.

    Known frames are pasted clean into the noisy input with flag 1 (GMD imputation), so the
    network sees the constraint itself and blends into it; the trunk has additive skips.
    """

    kind = "head"
    linear_input = False   # known frames and the flag are pasted into the input

    def __init__(self, feature_dim: int, channels=(64, 64, 64), n_styles: int = 0):
        super().__init__(4, 3, feature_dim, list(channels), n_styles, skips=True)

    def frame_input(self, x, known, mask):
        if mask is None:
            return torch.cat([x, x.new_zeros(*x.shape[:-1], 1)], dim=-1)
        m = mask.to(x.dtype)[..., None]
        return torch.cat([x * (1 - m) + known * m, m.expand(*x.shape[:-1], 1)], dim=-1)

    def architecture(self) -> dict:
        return {"kind": self.kind, "feature_dim": self.feature_dim, "channels": self.channels,
                "n_styles": self.n_styles}
