"""Long lines in overlapping windows: GMD-style extrapolation for models trained on short windows.

A denoiser trained on windows of W frames has never seen what holds a level over minutes. Run on a
whole long line at once, nothing keeps the slow components (the head's mean turn) at the data's
statistics. ``sample_in_windows`` therefore samples the line as windows of ``window`` frames, each
after the first starting with ``overlap`` frames of the window before it as known frames: the
model's own in-painting (the extrapolation case it was trained on) continues the motion without a
seam, and every window is a length the model was trained at. Known frames of the caller's own edits
stay known in every window that holds them.

Which models use it is a checkpoint setting: ``defaults.window`` / ``defaults.overlap`` (frames) in
the model's JSON (``windowing``); lines no longer than one window are sampled whole, as before.
Deterministic: the windows run in order from one generator.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Callable

import torch

from .models import Denoiser
from .sampling import Clip, SamplingPlan, sample


@dataclass(frozen=True)
class Windowing:
    window: int     # frames per window
    overlap: int    # frames each window takes over, as known frames, from the one before

    def __post_init__(self):
        if not 0 < self.overlap < self.window:
            raise ValueError(f"windowing needs 0 < overlap < window, got {self.overlap} / {self.window}")

    def starts(self, n_frames: int) -> list[int]:
        """First frame of each window; the last window ends at ``n_frames``."""
        if n_frames <= self.window:
            return [0]
        hop = self.window - self.overlap
        starts = list(range(0, n_frames - self.window, hop))
        return starts + [n_frames - self.window]


def windowing(config: dict) -> Windowing | None:
    """The checkpoint's windowing (``defaults.window`` / ``defaults.overlap``), or None."""
    defaults = config.get("defaults", {})
    if not defaults.get("window"):
        return None
    return Windowing(int(defaults["window"]), int(defaults["overlap"]))


def windows_for(config: dict, n_frames: int) -> Windowing | None:
    """The windowing a line of ``n_frames`` is sampled in; None: sampled whole (and batchable)."""
    plan = windowing(config)
    return plan if plan is not None and n_frames > plan.window else None


@torch.inference_mode()
def sample_in_windows(model: Denoiser, features: torch.Tensor | None, windows: Windowing, *, clip: Clip,
                      plan: SamplingPlan, progress: Callable[[int, int], None] | None = None) -> torch.Tensor:
    """``sample`` of the whole line ``clip`` over ``windows``: ``features [1, T, A]`` (or None) make
    each window's condition; the clip's own known frames / mask (the caller's edits over the whole
    line), blend, style and generator carry into every window. Returns ``[samples, T, D]``.
    ``progress`` sees the steps of all windows scaled to ``plan.steps``."""
    n_frames, samples, width = clip.n_frames, plan.samples, windows.window
    starts = windows.starts(n_frames)
    out = torch.zeros(samples, n_frames, model.decoder.out_features)
    done = torch.zeros(n_frames, dtype=torch.bool)     # frames an earlier window has produced
    for k, start in enumerate(starts):
        sl = slice(start, start + width)
        user = torch.zeros(width, dtype=torch.bool) if clip.mask is None else clip.mask[sl].bool()
        carried = done[sl] & ~user
        known = torch.zeros(samples, width, out.shape[2]) if clip.known is None else clip.known[sl].repeat(samples, 1, 1)
        known[:, carried] = out[:, sl][:, carried]
        window = replace(clip, cond=model.condition(None if features is None else features[:, sl], width),
                         known=None, mask=None, x_T=None)
        tick = None if progress is None else (lambda i, _n, k=k: progress((k * plan.steps + i) // len(starts),
                                                                           plan.steps))
        out[:, sl] = _sample_window(model, window, known, user | carried, per_sample=bool(carried.any()),
                                    plan=plan, progress=tick)
        done[sl] = True
    return out


def _sample_window(model: Denoiser, window: Clip, known: torch.Tensor, mask: torch.Tensor, *, per_sample: bool,
                   plan: SamplingPlan, progress) -> torch.Tensor:
    """One window. Frames carried over from the window before differ per sample, so then each sample
    is drawn with its own known frames (a clip has one set of known frames for all its samples)."""
    if not per_sample:
        edited = bool(mask.any())
        return sample(model, replace(window, known=known[0] if edited else None, mask=mask if edited else None),
                      plan, progress=progress)
    one = replace(plan, samples=1)
    rows = [sample(model, replace(window, known=known[i], mask=mask,
                                  style=None if window.style is None else window.style[i:i + 1]),
                   one, progress=progress if i == 0 else None) for i in range(plan.samples)]
    return torch.cat(rows)
