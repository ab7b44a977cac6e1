"""Building blocks shared by the face and head denoisers.

Both denoisers split into three parts so the sampler can exploit exact savings:
``encode_frames`` (per-frame, sees only x_t: computed once for the conditional and the
unconditional pass), ``trunk`` (the 64-channel temporal conv net, the only part that needs the
whole sequence) and ``decode_frames`` (per-frame and affine: guidance is applied before it).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn


def padded_length(n_frames: int, levels: int) -> int:
    """Smallest multiple of 2**levels that holds ``n_frames`` (the trunk halves time ``levels`` times)."""
    m = 1 << levels
    return -(-n_frames // m) * m


def pad_time(x: torch.Tensor, length: int) -> torch.Tensor:
    """Replicate-pad ``x [B, C, T]`` at the end of time to ``length`` frames."""
    extra = length - x.shape[-1]
    return x if extra == 0 else F.pad(x, (0, extra), mode="replicate")


class StepEmbedding(nn.Module):
    """Sinusoidal embedding of the diffusion step followed by a two-layer MLP."""

    def __init__(self, width: int):
        super().__init__()
        self.width = width
        self.mlp = nn.Sequential(nn.Linear(width, width), nn.SiLU(), nn.Linear(width, width))

    def forward(self, t: torch.Tensor) -> torch.Tensor:
        half = self.width // 2
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32) / half)
        angles = t.float()[:, None] * freqs[None]
        return self.mlp(torch.cat([angles.sin(), angles.cos()], dim=1))  # [B, width]


class ConditionBlock(nn.Module):
    """Concatenate the audio condition at this resolution, then a dimension-preserving conv."""

    def __init__(self, channels: int, cond_channels: int):
        super().__init__()
        self.conv = nn.Conv1d(channels + cond_channels, channels, 3, padding=1, padding_mode="replicate")

    def forward(self, h: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        if cond.shape[0] != h.shape[0]:  # one condition shared by every sample in the batch
            cond = cond.expand(h.shape[0], -1, -1)
        return F.silu(self.conv(torch.cat([h, cond], dim=1)))


class DownBlock(nn.Module):
    """Halve time with a stride-2 conv, then a k=3 conv."""

    def __init__(self, c_in: int, c_out: int):
        super().__init__()
        self.reduce = nn.Conv1d(c_in, c_out, 2, stride=2)
        self.conv = nn.Conv1d(c_out, c_out, 3, padding=1, padding_mode="replicate")

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return F.silu(self.conv(F.silu(self.reduce(h))))


class UpBlock(nn.Module):
    """Double time with a stride-2 transposed conv, then a k=3 conv."""

    def __init__(self, c_in: int, c_out: int):
        super().__init__()
        self.expand = nn.ConvTranspose1d(c_in, c_out, 2, stride=2)
        self.conv = nn.Conv1d(c_out, c_out, 3, padding=1, padding_mode="replicate")

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return F.silu(self.conv(F.silu(self.expand(h))))


@dataclass
class Condition:
    """Projected audio condition, precomputed once per clip at every trunk resolution.

    ``levels[i]`` is ``[B, C, Tp / 2**i]``; B is 1 (shared by every sample) or the batch size.
    """

    levels: list[torch.Tensor]
    n_frames: int

    def batched(self, batch: int) -> "Condition":
        return Condition([a.expand(batch, -1, -1) for a in self.levels], self.n_frames)

    def zeros_like(self) -> "Condition":
        """The null condition: zero projected audio, as seen in training under audio dropout."""
        return Condition([torch.zeros_like(a) for a in self.levels], self.n_frames)

    @staticmethod
    def cat(parts: "list[Condition]") -> "Condition":
        return Condition([torch.cat(ls, 0) for ls in zip(*(p.levels for p in parts))], parts[0].n_frames)


class AudioPyramid(nn.Module):
    """Trainable projection of frozen encoder features to the model width, avg-pooled per level.

    Pooling keeps the condition aligned in time with the motion at every level (the official
    release's reshape does not).
    """

    def __init__(self, feature_dim: int, width: int, levels: int):
        super().__init__()
        self.levels = levels
        self.project = nn.Linear(feature_dim, width)

    def forward(self, features: torch.Tensor | None, n_frames: int, keep: torch.Tensor | None = None) -> Condition:
        """``features [B, T, A]``, or ``None`` for the null condition; ``keep [B]`` zeroes dropped samples."""
        if features is None:
            a = torch.zeros(1, self.project.out_features, n_frames)
        else:
            a = self.project(features).transpose(1, 2)  # [B, C, T]
            if keep is not None:
                a = a * keep.to(a.dtype)[:, None, None]
        levels = [pad_time(a, padded_length(n_frames, self.levels))]
        for _ in range(self.levels):
            levels.append(F.avg_pool1d(levels[-1], 2))
        return Condition(levels, n_frames)


class ConvTrunk(nn.Module):
    """Temporal conv net: condition, reduce time ``levels`` times, restore it, conditioning after
    every block. ``skips=True`` adds each encoder level to the decoder output at that level
    (the head model); the face model has none, as in the paper.

    Any length works: time is replicate-padded to a multiple of 2**levels and cropped after.
    """

    def __init__(self, channels: list[int], cond_channels: int, skips: bool):
        super().__init__()
        self.levels = len(channels) - 1
        self.skips = skips
        self.cond_in = ConditionBlock(channels[0], cond_channels)
        self.down = nn.ModuleList(DownBlock(a, b) for a, b in zip(channels[:-1], channels[1:]))
        self.down_cond = nn.ModuleList(ConditionBlock(c, cond_channels) for c in channels[1:])
        self.up = nn.ModuleList(UpBlock(b, a) for a, b in reversed(list(zip(channels[:-1], channels[1:]))))
        self.up_cond = nn.ModuleList(ConditionBlock(c, cond_channels) for c in reversed(channels[:-1]))

    def forward(self, h: torch.Tensor, cond: Condition) -> torch.Tensor:
        """``h [B, C0, T]`` -> ``[B, C0, T]``."""
        n = h.shape[-1]
        h = self.cond_in(pad_time(h, padded_length(n, self.levels)), cond.levels[0])
        encoded = [h]
        for i, (down, cb) in enumerate(zip(self.down, self.down_cond)):
            h = cb(down(h), cond.levels[i + 1])
            encoded.append(h)
        for j, (up, cb) in enumerate(zip(self.up, self.up_cond)):
            level = self.levels - 1 - j
            h = cb(up(h), cond.levels[level])
            if self.skips:
                h = h + encoded[level]
        return h[..., :n]


class Denoiser(nn.Module):
    """x0-predicting diffusion denoiser: per-frame FC encoder + step embedding, conv trunk
    conditioned on projected audio, optional style vector, zero-initialised per-frame FC decoder.

    Subclasses choose what a frame's input is (``frame_input``) and whether the trunk has skips.
    """

    kind = "base"
    linear_input = True   # frame_input is the identity: the sampler may work in encoder space

    def __init__(self, in_features: int, out_features: int, feature_dim: int, channels: list[int],
                 n_styles: int, skips: bool):
        super().__init__()
        width = channels[0]
        self.channels = list(channels)
        self.feature_dim = feature_dim
        self.n_styles = n_styles
        self.encoder = nn.Linear(in_features, width)
        self.step_embedding = StepEmbedding(width)
        self.audio = AudioPyramid(feature_dim, width, len(channels) - 1)
        self.trunk = ConvTrunk(self.channels, width, skips)
        self.style = nn.Embedding(n_styles, width) if n_styles else None
        self.decoder = nn.Linear(width, out_features)
        nn.init.zeros_(self.decoder.weight)
        nn.init.zeros_(self.decoder.bias)

    def frame_input(self, x: torch.Tensor, known: torch.Tensor | None, mask: torch.Tensor | None) -> torch.Tensor:
        return x

    def condition(self, features: torch.Tensor | None, n_frames: int, keep: torch.Tensor | None = None) -> Condition:
        return self.audio(features, n_frames, keep)

    def embed(self, projected: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        """Encoder output (after its linear map and bias) -> frame features with the step embedding."""
        return F.silu(projected) + self.step_embedding(t.reshape(-1))[:, None, :]

    def encode_frames(self, x: torch.Tensor, t: torch.Tensor, known=None, mask=None) -> torch.Tensor:
        """``x [B, T, in]`` -> ``[B, T, C0]``: per-frame features plus the step embedding."""
        return self.embed(self.encoder(self.frame_input(x, known, mask)), t)

    def features(self, h: torch.Tensor, cond: Condition, style: torch.Tensor | None = None) -> torch.Tensor:
        """Trunk on ``[B, T, C0]`` frame features; adds the style vector when given."""
        h = self.trunk(h.transpose(1, 2), cond).transpose(1, 2)
        if style is not None and self.style is not None:
            h = h + self.style(style)[:, None, :]
        return h

    def decode_frames(self, h: torch.Tensor) -> torch.Tensor:
        return self.decoder(h)

    def forward(self, x, t, cond: Condition, style=None, known=None, mask=None) -> torch.Tensor:
        return self.decode_frames(self.features(self.encode_frames(x, t, known, mask), cond, style))

    def architecture(self) -> dict:
        raise NotImplementedError
