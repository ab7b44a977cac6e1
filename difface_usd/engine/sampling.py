"""The sampling loop: classifier-free guidance, editing masks and GMD imputation.

Two exact ways to carry the noisy sample x_t from step to step (``sample`` picks one):

* **Encoder space** (the face model). The network sees x_t only through its first linear map
  ``W_e`` and its prediction is affine in the trunk features (``x0 = W_d h + b_d``, or the known
  values under an edit mask). Every sampler update is affine too, so ``u_t = W_e x_t`` follows
  exactly: ``u_prev = c_xt u_t + c_x0 W_e x0 + sigma W_e z``, with ``W_e x0 = (W_e W_d) h + W_e b_d``
  and ``W_e z ~ N(0, W_e W_e^T)`` drawn as ``L eps`` (Cholesky). Each step then costs a 64-channel
  trunk instead of two ``V*3 x 64`` matrix products, noise for ``V*3`` values and a ``V*3`` update
  per frame; the full-size output is decoded once, after the last step (which returns x0).
  Same distribution as sampling in data space; with DDIM, the same trajectory from the same x_T.
* **Data space** (the head model, whose input also carries pasted known frames and a flag).

Edits: the predicted x0 is pulled onto the known frames before every posterior step. Pasting alone
leaves a jump wherever the network's guess next to a keyframe disagrees with it (measured: 3-4x
the ordinary frame-to-frame step with the shipped head model), so the correction made at each known
frame is spread to its unknown neighbours with a raised-cosine falloff (``EditBlend``) — an additive
offset layer, as an animator would key it. Known frames stay exact; the correction is linear, so
both spaces above carry it exactly.

Bounds: when the checkpoint has them (``training.prediction_bounds``), the predicted x0 is kept
inside the box of the training data (per output in data space, per channel of ``W_e x0`` in encoder
space, and per output for the final decode). In-distribution trajectories never touch the box;
it stops an ancestral chain that drifts off the data from running away.

Noise is drawn from one seeded generator with a fixed chunk size, so results are bit-identical
run to run; memory is linear in length.
"""
from __future__ import annotations

from typing import Callable

import torch

from .diffusion import Scheduler, Step
from .models import Condition, Denoiser

CHUNK_FRAMES = 1024  # part of the noise stream: changing it changes every sample


def _chunks(n: int):
    for start in range(0, n, CHUNK_FRAMES):
        yield slice(start, min(n, start + CHUNK_FRAMES))


def draw_noise(out: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    """Fill ``out [B, T, D]`` with N(0, 1) chunk by chunk (same stream whatever T is)."""
    for sl in _chunks(out.shape[1]):
        out[:, sl].normal_(generator=generator)
    return out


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


class EditBlend:
    """Weights that spread corrections made at known frames to the frames around them.

    For a frame t between known frames l and r (distances dl, dr) the correction is
    ``c(dl) (1 - S) delta_l + c(dr) S delta_r`` with ``S`` the smoothstep of dl / (dl + dr) and
    ``c(d) = (1 + cos(pi d / radius)) / 2`` for d < radius, else 0: continuous, equal to the
    known frame's own correction there, zero slope at both ends, and gone beyond ``radius``
    frames (so long gaps keep the model's own motion). ``radius = 0``: plain pasting.

    A gap between two known frames at most ``bridge`` frames long is bridged instead: the two
    corrections hand over across the whole gap, ``(1 - S) delta_l + S delta_r``. A keyframe far from
    the current animation (a jaw opened by 17 mm) inside a short range otherwise fades out within
    ``radius`` frames, a drop of 8-15 mm a frame where the model's own motion is 1-8 mm.
    """

    def __init__(self, mask: torch.Tensor, radius: float, bridge: float = 0.0, every_step: bool = True):
        self.every_step = every_step
        n = mask.shape[0]
        t = torch.arange(n)
        self.known = torch.nonzero(mask).squeeze(1)                   # [K] known frame indices
        k = self.known.shape[0]
        # A lone keyframe's own x0 is pulled toward the key pasted into x_t, so the correction the
        # final blend spreads is measured against its unknown neighbours' x0 instead.
        inner = (self.known > 0) & (self.known < n - 1)
        lone = inner.clone()
        lone[inner] = ~mask[self.known[inner] - 1] & ~mask[self.known[inner] + 1]
        self.lone = lone if not every_step else torch.zeros_like(lone)
        left = torch.searchsorted(self.known, t, right=True) - 1      # last known <= t, -1: none
        right = torch.searchsorted(self.known, t)                     # first known >= t, K: none
        has_l, has_r = left >= 0, right < k
        self.left, self.right = left.clamp(min=0), right.clamp(max=max(k - 1, 0))
        dl = (t - self.known[self.left]).double() if k else torch.zeros(n, dtype=torch.double)
        dr = (self.known[self.right] - t).double() if k else torch.zeros(n, dtype=torch.double)

        def falloff(d):
            if radius <= 0:
                return torch.zeros_like(d)
            return torch.where(d < radius, 0.5 * (1 + torch.cos(torch.pi * d.clamp(max=radius) / radius)), 0.0)

        lam = torch.where(has_l & has_r, dl / (dl + dr).clamp(min=1), torch.where(has_l, 0.0, 1.0))
        smooth = lam * lam * (3 - 2 * lam)
        w_l = falloff(dl) * (1 - smooth) * has_l
        w_r = falloff(dr) * smooth * has_r
        bridged = has_l & has_r & (dl + dr <= bridge)
        w_l, w_r = torch.where(bridged, 1 - smooth, w_l), torch.where(bridged, smooth, w_r)
        w_l[mask], w_r[mask] = 1.0, 0.0                               # a known frame takes its own
        self.w_l, self.w_r = w_l.float()[:, None], w_r.float()[:, None]

    def apply(self, x0: torch.Tensor, delta: torch.Tensor, sl: slice = slice(None)) -> None:
        """``x0 [S, T_sl, D] += spread(delta)`` in place; ``delta [S, K, D]`` = known - x0 at the
        known frames (the caller still pastes the known frames, which rounding could miss by an ulp)."""
        x0.add_(self.w_l[sl] * delta[:, self.left[sl]]).add_(self.w_r[sl] * delta[:, self.right[sl]])


class DataSpaceState:
    """x_t kept at full size ``[S, T, D]``, updated in place chunk by chunk."""

    def __init__(self, model: Denoiser, x_T: torch.Tensor, known, mask, generator, blend: EditBlend | None,
                 bounds: dict | None = None):
        self.model, self.x, self.known, self.mask, self.gen = model, x_T, known, mask, generator
        self.blend = blend
        self.box = _box(bounds, "x0")
        self.noise = torch.empty(x_T.shape[0], min(x_T.shape[1], CHUNK_FRAMES), x_T.shape[2])

    def _edit(self, sl):
        if self.mask is None:
            return None, None
        s = self.x.shape[0]
        return self.known[None, sl].expand(s, -1, -1), self.mask[None, sl].expand(s, -1)

    def frame_features(self, t: torch.Tensor) -> torch.Tensor:
        return torch.cat([self.model.encode_frames(self.x[:, sl], t, *self._edit(sl))
                          for sl in _chunks(self.x.shape[1])], dim=1)

    def step(self, h: torch.Tensor, step: Step) -> None:
        final = step.c_xt == 0.0 and step.sigma == 0.0             # this step returns x0 itself
        blend = self.blend if self.blend is not None and (self.blend.every_step or final) else None
        delta = _known_corrections(self.model, h, self.known, blend, self.box)
        for sl in _chunks(self.x.shape[1]):
            x0 = _edited_x0(self.model, h, sl, self.box, self.known, self.mask, blend, delta)
            xs = self.x[:, sl]
            xs.mul_(step.c_xt).add_(x0, alpha=step.c_x0)
            if step.sigma > 0.0:
                xs.add_(self.noise[:, : xs.shape[1]].normal_(generator=self.gen), alpha=step.sigma)

    def result(self) -> torch.Tensor:
        return self.x


class EncoderSpaceState:
    """Only ``u_t = W_e x_t`` ``[S, T, C]`` is kept; the output is decoded once at the end."""

    def __init__(self, model: Denoiser, u_T: torch.Tensor, known, mask, generator, out_features: int,
                 blend: EditBlend | None, bounds: dict | None = None):
        we = model.encoder.weight.detach().double()                  # [C, D]
        self.model, self.u, self.mask, self.gen, self.blend = model, u_T, mask, generator, blend
        self.bias = model.encoder.bias.detach()
        self.mix = (we @ model.decoder.weight.detach().double()).float()   # W_e W_d  [C, C]
        self.offset = (we @ model.decoder.bias.detach().double()).float()  # W_e b_d  [C]
        self.known = known
        self.known_u = None if known is None else (known.double() @ we.T).float()   # W_e x_known [T, C]
        self.chol = noise_factor(model)
        self.out_features = out_features
        self.h = None
        self.box, self.u_box = _box(bounds, "x0"), _box(bounds, "u0")

    def frame_features(self, t: torch.Tensor) -> torch.Tensor:
        return self.model.embed(self.u + self.bias, t)

    def step(self, h: torch.Tensor, step: Step) -> None:
        self.h = h
        if step.c_xt == 0.0 and step.sigma == 0.0:
            return                                   # the last step returns x0 itself: decode it
        w0 = _clamp(torch.addmm(self.offset, h.reshape(-1, h.shape[-1]), self.mix.T).view_as(self.u), self.u_box)
        if self.mask is not None:
            if self.blend is not None and self.blend.every_step:
                k = self.blend.known
                self.blend.apply(w0, self.known_u[None, k] - w0[:, k])
            torch.where(self.mask[None, :, None], self.known_u[None], w0, out=w0)
        self.u.mul_(step.c_xt).add_(w0, alpha=step.c_x0)
        if step.sigma > 0.0:
            self.u.add_(draw_noise(torch.empty_like(self.u), self.gen) @ self.chol.T, alpha=step.sigma)

    def result(self) -> torch.Tensor:
        s, n, _ = self.h.shape
        out = torch.empty(s, n, self.out_features)
        delta = _known_corrections(self.model, self.h, self.known, self.blend, self.box)
        for sl in _chunks(n):
            out[:, sl] = _edited_x0(self.model, self.h, sl, self.box, self.known, self.mask, self.blend, delta)
        return out


def _known_corrections(model: Denoiser, h: torch.Tensor, known, blend: EditBlend | None, box):
    """``known - x0`` at the known frames ``[S, K, D]`` for the blend (the decoder is per frame, so
    only those frames are decoded); None without a blend."""
    if blend is None:
        return None
    x0 = _clamp(model.decode_frames(h[:, blend.known]), box)
    if blend.lone.any():
        lone = blend.known[blend.lone]
        x0[:, blend.lone] = 0.5 * (_clamp(model.decode_frames(h[:, lone - 1]), box)
                                   + _clamp(model.decode_frames(h[:, lone + 1]), box))
    return known[None, blend.known] - x0


def _edited_x0(model: Denoiser, h: torch.Tensor, sl: slice, box, known, mask, blend, delta) -> torch.Tensor:
    """Decoded x0 of the frames ``sl``: kept in the box, corrections blended in, known frames pasted."""
    x0 = _clamp(model.decode_frames(h[:, sl]), box)
    if mask is not None:
        if delta is not None:
            blend.apply(x0, delta, sl)
        torch.where(mask[None, sl, None], known[None, sl], x0, out=x0)
    return x0


def _box(bounds: dict | None, name: str):
    if not bounds or f"bounds.{name}_low" not in bounds:
        return None
    return bounds[f"bounds.{name}_low"].float(), bounds[f"bounds.{name}_high"].float()


def _clamp(x: torch.Tensor, box) -> torch.Tensor:
    return x if box is None else x.clamp_(box[0], box[1])


def noise_factor(model: Denoiser) -> torch.Tensor:
    """Cholesky factor L of W_e W_e^T, so ``L eps`` (eps ~ N(0, I_C)) is distributed as ``W_e z``."""
    we = model.encoder.weight.detach().double()
    cov = we @ we.T
    jitter = 1e-10 * cov.diagonal().mean()
    return torch.linalg.cholesky(cov + jitter * torch.eye(cov.shape[0], dtype=cov.dtype)).float()


@torch.inference_mode()
def sample(model: Denoiser, cond: Condition, scheduler: Scheduler, *, steps: int, samples: int,
           out_features: int, guidance: float, generator: torch.Generator,
           known: torch.Tensor | None = None, mask: torch.Tensor | None = None,
           style: torch.Tensor | None = None, x_T: torch.Tensor | None = None,
           blend_frames: float = 0.0, bridge_frames: float = 0.0, blend_every_step: bool = True, bounds: dict | None = None, space: str = "auto",
           progress: Callable[[int, int], None] | None = None) -> torch.Tensor:
    """Draw ``samples`` sequences ``[samples, T, out_features]`` in the model's normalised space.

    ``known [T, out]`` and ``mask [T]`` (bool): frames under the mask are replaced in the predicted
    x0 before every posterior step (and, for the head model, pasted clean into its input with
    flag 1), so the result equals ``known`` there exactly; ``blend_frames`` > 0 spreads each
    correction over that many frames around its known frame, ``bridge_frames`` hands corrections
    over across gaps between known frames up to that long (``EditBlend``). ``bounds``: the
    checkpoint's ``bounds.*`` tensors (see the module docstring). ``x_T``: optional starting noise
    ``[samples, T, out]`` (default: drawn from ``generator``). ``space``: ``"encoder"``, ``"data"``
    or ``"auto"`` (encoder space whenever the model's input is linear).
    """
    n = cond.n_frames
    mask = None if mask is None else mask.bool()
    blend = EditBlend(mask, blend_frames, bridge_frames, blend_every_step) if mask is not None and mask.any() and blend_frames > 0 else None
    use_encoder = model.linear_input if space == "auto" else space == "encoder"
    if use_encoder:
        if x_T is not None:
            u_T = x_T @ model.encoder.weight.T
        else:
            u_T = draw_noise(torch.empty(samples, n, model.encoder.out_features), generator) @ noise_factor(model).T
        state = EncoderSpaceState(model, u_T, known, mask, generator, out_features, blend, bounds)
    else:
        x = x_T.clone() if x_T is not None else draw_noise(torch.empty(samples, n, out_features), generator)
        state = DataSpaceState(model, x, known, mask, generator, blend, bounds)
    plan = scheduler.set_timesteps(steps)
    for i, step in enumerate(plan):
        h = guided_features(model, state.frame_features(torch.tensor([step.t])), cond, guidance, style)
        state.step(h, step)
        if progress is not None:
            progress(i + 1, len(plan))
    return state.result()
