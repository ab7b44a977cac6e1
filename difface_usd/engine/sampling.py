"""The sampling loop: classifier-free guidance, editing masks and GMD imputation.

Memory and time stay linear in length: the per-frame encoder, decoder, mask overwrite and
posterior update run over fixed-size time chunks, in place on one ``x_t`` buffer; only the
64-channel trunk sees the whole sequence. Noise is drawn chunk by chunk from one seeded
generator with a fixed chunk size, so results are bit-identical run to run.
"""
from __future__ import annotations

from typing import Callable

import torch

from .diffusion import Scheduler
from .models import Condition, Denoiser

CHUNK_FRAMES = 1024  # part of the noise stream: changing it changes every sample


def _chunks(n: int):
    for start in range(0, n, CHUNK_FRAMES):
        yield slice(start, min(n, start + CHUNK_FRAMES))


def guided_features(model: Denoiser, h0: torch.Tensor, cond: Condition, guidance: float,
                    style: torch.Tensor | None) -> torch.Tensor:
    """Trunk features under classifier-free guidance ``uncond + s * (cond - uncond)``.

    The decoder is affine, so guiding the features and decoding once equals guiding the decoded
    outputs. s = 1 and s = 0 run a single pass (exactly the conditional / unconditional model);
    otherwise both passes run as one batch on the shared encoder output ``h0``.
    """
    b = h0.shape[0]
    if guidance == 1.0:
        return model.features(h0, cond.batched(b), style)
    if guidance == 0.0:
        return model.features(h0, cond.zeros_like().batched(b), style)
    both = Condition.cat([cond.batched(b), cond.zeros_like().batched(b)])
    st = None if style is None else torch.cat([style, style])
    h = model.features(torch.cat([h0, h0]), both, st)
    h_cond, h_uncond = h[:b], h[b:]
    return h_uncond.add_(h_cond - h_uncond, alpha=guidance)


def draw_noise(out: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """Fill ``out [B, T, D]`` with N(0, 1) chunk by chunk (same stream whatever T is)."""
    for sl in _chunks(out.shape[1]):
        out[:, sl].normal_(generator=generator)
    return out


@torch.inference_mode()
def sample(model: Denoiser, cond: Condition, scheduler: Scheduler, *, steps: int, samples: int,
           out_features: int, guidance: float, generator: torch.Generator,
           known: torch.Tensor | None = None, mask: torch.Tensor | None = None,
           style: torch.Tensor | None = None,
           progress: Callable[[int, int], None] | None = None) -> torch.Tensor:
    """Draw ``samples`` sequences ``[samples, T, out_features]`` in the model's normalised space.

    ``known [T, out]`` and ``mask [T]`` (bool): frames under the mask are replaced in the predicted
    x0 before every posterior step (and, for the head model, pasted clean into its input with
    flag 1), so the result equals ``known`` there exactly.
    """
    n = cond.n_frames
    x = draw_noise(torch.empty(samples, n, out_features), generator)
    noise = torch.empty(samples, min(n, CHUNK_FRAMES), out_features)
    if mask is not None:
        mask = mask.bool()
        known_b = known[None].expand(samples, -1, -1)
        mask_b = mask[None].expand(samples, -1)
    plan = scheduler.set_timesteps(steps)
    for i, step in enumerate(plan):
        t = torch.tensor([step.t])
        h0 = torch.cat([model.encode_frames(x[:, sl], t, *_edit_slices(known, mask, samples, sl))
                        for sl in _chunks(n)], dim=1)
        h = guided_features(model, h0, cond, guidance, style)
        for sl in _chunks(n):
            x0 = model.decode_frames(h[:, sl])
            if mask is not None:
                torch.where(mask_b[:, sl, None], known_b[:, sl], x0, out=x0)
            xs = x[:, sl]
            xs.mul_(step.c_xt).add_(x0, alpha=step.c_x0)
            if step.sigma > 0.0:
                eps = noise[:, : xs.shape[1]].normal_(generator=generator)
                xs.add_(eps, alpha=step.sigma)
        if progress is not None:
            progress(i + 1, len(plan))
    return x


def _edit_slices(known, mask, samples, sl):
    if mask is None:
        return None, None
    return known[None, sl].expand(samples, -1, -1), mask[None, sl].expand(samples, -1)
