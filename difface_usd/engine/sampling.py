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

Noise is drawn from one seeded generator per clip with a fixed chunk size, so results are
bit-identical run to run; memory is linear in length.

Batches: ``sample_many`` runs one loop over clips of different lengths that share a model and a
``SamplingPlan`` (the trunk in ``trunk.FastTrunk`` keeps each clip inside its own frames; every
other step is per frame). ``sample`` is a batch of one, so a clip gives the same bits alone or in
a batch.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import torch
import torch.nn.functional as F

from .diffusion import Scheduler, Step
from .models import Condition, Denoiser
from .trunk import ConditionTerms, FastTrunk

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



@dataclass(frozen=True)
class SamplingPlan:
    """What every clip of one sampling loop shares."""

    scheduler: Scheduler
    steps: int
    guidance: float
    samples: int = 1
    bounds: dict | None = None      # the checkpoint's ``bounds.*`` tensors (module docstring)
    space: str = "auto"             # "encoder", "data" or "auto" (encoder space when the input is linear)


@dataclass
class Clip:
    """One clip's own inputs to a sampling loop.

    ``known [T, out]`` and ``mask [T]`` (bool): frames under the mask are replaced in the predicted
    x0 before every posterior step (and, for the head model, pasted clean into its input with flag
    1), so the result equals ``known`` there exactly; ``blend_frames`` > 0 spreads each correction
    over that many frames around its known frame, ``bridge_frames`` hands corrections over across
    gaps between known frames up to that long (``EditBlend``). ``style [samples]``: style
    indices. ``x_T``: optional starting noise ``[samples, T, out]`` (default: drawn from ``generator``).
    """

    cond: Condition
    generator: torch.Generator
    known: torch.Tensor | None = None
    mask: torch.Tensor | None = None
    blend_frames: float = 0.0
    bridge_frames: float = 0.0      # gaps between known frames up to this long are bridged (EditBlend)
    blend_every_step: bool = True   # False: the blend is applied to the final x0 only
    style: torch.Tensor | None = None
    x_T: torch.Tensor | None = None

    @property
    def n_frames(self) -> int:
        return self.cond.n_frames


class _Edit:
    """A clip's known frames in the space being sampled, and the blend that spreads them."""

    def __init__(self, clip: Clip, known: torch.Tensor):
        self.mask = clip.mask.bool()
        self.known = known
        self.blend = EditBlend(self.mask, clip.blend_frames, clip.bridge_frames, clip.blend_every_step) \
            if clip.blend_frames > 0 else None

    @staticmethod
    def of(clip: Clip, known: torch.Tensor | None) -> "_Edit | None":
        return None if clip.mask is None or not clip.mask.any() else _Edit(clip, known)

    def impose(self, x0: torch.Tensor, *, final: bool = True) -> None:
        """Blend the corrections in (every step, or on the ``final`` x0 only, as the blend says)
        and paste the known frames into ``x0 [S, T, D]``, in place."""
        blend = self.blend
        if blend is not None and (blend.every_step or final):
            k = blend.known
            reference = x0[:, k]
            if blend.lone.any():        # a lone key's own x0 leans to the key: use its neighbours'
                lone = k[blend.lone]
                reference[:, blend.lone] = 0.5 * (x0[:, lone - 1] + x0[:, lone + 1])
            blend.apply(x0, self.known[None, k] - reference)
        x0.copy_(torch.where(self.mask[None, :, None], self.known[None], x0))


class _Rows:
    """Where each clip's samples live in the batch: rows ``c * S .. (c + 1) * S``, frames ``:n_c``."""

    def __init__(self, clips: list[Clip], samples: int, width: int):
        self.clips, self.samples, self.width = clips, samples, width

    def views(self, buf: torch.Tensor):
        """``(clip, buf[rows of the clip, :n_clip])`` for every clip."""
        s = self.samples
        for c, clip in enumerate(self.clips):
            yield clip, buf[c * s:(c + 1) * s, : clip.n_frames]

    def fill(self, buf: torch.Tensor, per_clip) -> torch.Tensor:
        """Copy ``per_clip(clip) [S, n_clip, ...]`` into each clip's rows of ``buf`` (None: leave them)."""
        for clip, view in self.views(buf):
            value = per_clip(clip)
            if value is not None:
                view.copy_(value)
        return buf


class _Guidance:
    """The trunk rows of one loop under classifier-free guidance ``uncond + s * (cond - uncond)``:
    s = 1 and s = 0 run a single pass, otherwise both passes share their frame features."""

    def __init__(self, trunk: FastTrunk, clips: list[Clip], plan: SamplingPlan):
        s, g = plan.samples, plan.guidance
        conds = [c.cond for c in clips for _ in range(s)]
        nulls = {id(c): c.cond.zeros_like() for c in clips}
        null_rows = [nulls[id(c)] for c in clips for _ in range(s)]
        rows = conds if g == 1.0 else null_rows if g == 0.0 else conds + null_rows
        self.distinct, passes = len(conds), len(rows) // len(conds)
        self.guidance, self.trunk = g, trunk
        self.terms: ConditionTerms = trunk.condition_terms(rows, list(range(self.distinct)) * passes)
        styles = [c.style for c in clips]
        if any(st is None for st in styles) and not all(st is None for st in styles):
            raise ValueError("clips of one sampling loop must all have a style or all have none")
        self.style = None if styles[0] is None else torch.cat(styles).repeat(passes)

    @property
    def width(self) -> int:
        return self.terms.layout.width

    def features(self, h0: torch.Tensor) -> torch.Tensor:
        h = self.trunk(h0, self.terms, self.style)
        if h.shape[0] == self.distinct:
            return h
        h_cond, h_uncond = h[: self.distinct], h[self.distinct:]
        return h_uncond.add_(h_cond - h_uncond, alpha=self.guidance)


class DataSpaceState:
    """x_t kept at full size ``[rows, width, D]``, updated in place."""

    def __init__(self, model: Denoiser, rows: _Rows, plan: SamplingPlan):
        self.model, self.rows = model, rows
        d = model.decoder.out_features
        self.x = rows.fill(torch.zeros(len(rows.clips) * rows.samples, rows.width, d), lambda c: c.x_T if c.x_T
                           is not None else draw_noise(torch.empty(rows.samples, c.n_frames, d), c.generator))
        self.edits = [_Edit.of(c, c.known) for c in rows.clips]
        self.box = _box(plan.bounds, "x0")
        self.known = self.mask = None
        if any(self.edits):
            self.known = rows.fill(torch.zeros_like(self.x), lambda c: None if c.mask is None else c.known)
            mask = torch.zeros(self.x.shape[:2], dtype=torch.bool)
            self.mask = rows.fill(mask, lambda c: None if c.mask is None else c.mask.bool())

    def frame_projection(self) -> torch.Tensor:
        return self.model.encoder(self.model.frame_input(self.x, self.known, self.mask))

    def step(self, h: torch.Tensor, step: Step) -> None:
        final = step.c_xt == 0.0 and step.sigma == 0.0             # this step returns x0 itself
        x0 = _decode(self.model, h, self.box, self.rows, self.edits, final=final)
        self.x.mul_(step.c_xt).add_(x0, alpha=step.c_x0)
        if step.sigma > 0.0:
            _add_noise(self.x, self.rows, step.sigma)

    def result(self, h: torch.Tensor) -> list[torch.Tensor]:
        return [view.clone() for _, view in self.rows.views(self.x)]


class EncoderSpaceState:
    """Only ``u_t = W_e x_t`` ``[rows, width, C]`` is kept; the output is decoded once at the end."""

    def __init__(self, model: Denoiser, rows: _Rows, plan: SamplingPlan):
        we = model.encoder.weight.detach().double()                  # [C, D]
        self.model, self.rows = model, rows
        self.bias = model.encoder.bias.detach()
        self.mix = (we @ model.decoder.weight.detach().double()).float().T.contiguous()   # (W_e W_d)^T  [C, C]
        self.offset = (we @ model.decoder.bias.detach().double()).float()                 # W_e b_d  [C]
        self.chol = noise_factor(model).T.contiguous()
        c = we.shape[0]
        self.u = rows.fill(torch.zeros(len(rows.clips) * rows.samples, rows.width, c), self._u_T)
        self.edits = [_Edit.of(clip, clip.known) for clip in rows.clips]
        self.u_edits = [None if e is None else _Edit.of(clip, (clip.known.double() @ we.T).float())
                        for clip, e in zip(rows.clips, self.edits)]   # W_e x_known [T, C]
        self.box, self.u_box = _box(plan.bounds, "x0"), _box(plan.bounds, "u0")

    def _u_T(self, clip: Clip) -> torch.Tensor:
        if clip.x_T is not None:
            return clip.x_T @ self.model.encoder.weight.detach().T
        z = draw_noise(torch.empty(self.rows.samples, clip.n_frames, self.chol.shape[0]), clip.generator)
        return z @ self.chol

    def frame_projection(self) -> torch.Tensor:
        return self.u + self.bias

    def step(self, h: torch.Tensor, step: Step) -> None:
        if step.c_xt == 0.0 and step.sigma == 0.0:
            return                                   # the last step returns x0 itself: decode it
        w0 = _clamp(torch.addmm(self.offset, h.reshape(-1, h.shape[-1]), self.mix).view_as(self.u), self.u_box)
        for (_, view), edit in zip(self.rows.views(w0), self.u_edits):
            if edit is not None:
                edit.impose(view, final=False)       # the final x0 is decoded (and blended) in result()
        self.u.mul_(step.c_xt).add_(w0, alpha=step.c_x0)
        if step.sigma > 0.0:
            _add_noise(self.u, self.rows, step.sigma, self.chol)

    def result(self, h: torch.Tensor) -> list[torch.Tensor]:
        out = []
        for (clip, hv), edit in zip(self.rows.views(h), self.edits):
            x0 = _clamp(self.model.decode_frames(hv), self.box)
            if edit is not None:
                edit.impose(x0)
            out.append(x0)
        return out


def _decode(model: Denoiser, h: torch.Tensor, box, rows: _Rows, edits: list, *, final: bool) -> torch.Tensor:
    """Decoded x0 of every row: kept in the box, each clip's corrections blended in and known frames pasted."""
    x0 = _clamp(model.decode_frames(h), box)
    for (_, view), edit in zip(rows.views(x0), edits):
        if edit is not None:
            edit.impose(view, final=final)
    return x0


def _add_noise(x: torch.Tensor, rows: _Rows, sigma: float, factor: torch.Tensor | None = None) -> None:
    """``x += sigma * z`` with each clip's noise from its own generator (``z @ factor`` when given)."""
    z = torch.zeros_like(x)
    rows.fill(z, lambda c: draw_noise(torch.empty(rows.samples, c.n_frames, x.shape[-1]), c.generator))
    x.add_(z if factor is None else (z.view(-1, z.shape[-1]) @ factor).view_as(z), alpha=sigma)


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


def fast_trunk(model: Denoiser) -> FastTrunk:
    """The model's inference trunk, rebuilt only when a weight changed in place (training)."""
    version = sum(p._version for p in model.parameters())
    cached = model.__dict__.get("_fast_trunk")
    if cached is None or cached[0] != version:
        cached = (version, FastTrunk(model))
        model.__dict__["_fast_trunk"] = cached
    return cached[1]


@torch.inference_mode()
def sample_many(model: Denoiser, clips: list[Clip], plan: SamplingPlan, *,
                progress: Callable[[int, int], None] | None = None,
                inspect: Callable[[int, Step, torch.Tensor, object], None] | None = None) -> list[torch.Tensor]:
    """Draw ``plan.samples`` sequences ``[samples, T_clip, out]`` per clip, in the model's
    normalised space, in one loop; each clip's result is the same as ``sample`` of it alone.
    ``inspect(i, step, features, state)`` sees every step before it is taken (diagnostics:
    ``scripts/head_probe.py``); it must not change them."""
    if not clips:
        return []
    guide = _Guidance(fast_trunk(model), clips, plan)
    rows = _Rows(clips, plan.samples, guide.width)
    use_encoder = model.linear_input if plan.space == "auto" else plan.space == "encoder"
    state = (EncoderSpaceState if use_encoder else DataSpaceState)(model, rows, plan)
    steps = plan.scheduler.set_timesteps(plan.steps)
    embedding = model.step_embedding(torch.tensor([s.t for s in steps]))      # [steps, C]
    h = None
    for i, step in enumerate(steps):
        h0 = F.silu(state.frame_projection()).add_(embedding[i])
        h = guide.features(h0)
        if inspect is not None:
            inspect(i, step, h, state)
        state.step(h, step)
        if progress is not None:
            progress(i + 1, len(steps))
    return state.result(h)


def sample(model: Denoiser, clip: Clip, plan: SamplingPlan, *,
           progress: Callable[[int, int], None] | None = None) -> torch.Tensor:
    """``plan.samples`` sequences ``[samples, T, out]`` for one clip (a batch of one)."""
    return sample_many(model, [clip], plan, progress=progress)[0]
