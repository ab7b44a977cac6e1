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

from dataclasses import dataclass
from typing import Callable

import torch

from .models import Condition, Denoiser
from .sampling import sample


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


def sample_line(model: Denoiser, cond: Condition, scheduler, *, features: torch.Tensor | None, config: dict,
                **options) -> torch.Tensor:
    """``sample`` for a whole line, in windows when ``config`` asks for them and the line is longer
    than one window (``features`` ``[1, T, A]`` or None: each window's condition is made from them)."""
    plan = windowing(config)
    if plan is None or cond.n_frames <= plan.window:
        return sample(model, cond, scheduler, **options)
    return sample_in_windows(model, features, cond.n_frames, plan, scheduler=scheduler, **options)


@torch.inference_mode()
def sample_in_windows(model: Denoiser, features: torch.Tensor | None, n_frames: int, plan: Windowing, *,
                      samples: int, out_features: int, known: torch.Tensor | None = None,
                      mask: torch.Tensor | None = None, progress: Callable[[int, int], None] | None = None,
                      **options) -> torch.Tensor:
    """``sample`` over ``plan``'s windows: ``features [1, T, A]`` (or None), ``known [T, D]`` /
    ``mask [T]`` the caller's edits over the whole line; ``options`` go to ``sample`` unchanged
    (scheduler, steps, guidance, generator, blend_frames, bounds). Returns ``[samples, T, D]``.
    ``progress`` sees the steps of all windows scaled to ``steps``."""
    starts = plan.starts(n_frames)
    out = torch.zeros(samples, n_frames, out_features)
    done = torch.zeros(n_frames, dtype=torch.bool)     # frames an earlier window has produced
    steps = options["steps"]
    for k, start in enumerate(starts):
        sl = slice(start, start + plan.window)
        user = torch.zeros(plan.window, dtype=torch.bool) if mask is None else mask[sl].bool()
        carried = done[sl] & ~user
        known_w = torch.zeros(samples, plan.window, out_features) if known is None else known[sl].repeat(samples, 1, 1)
        known_w[:, carried] = out[:, sl][:, carried]
        cond = model.condition(None if features is None else features[:, sl], plan.window)
        tick = None if progress is None else (lambda i, _n, k=k: progress((k * steps + i) // len(starts), steps))
        out[:, sl] = _sample_window(model, cond, known_w, user | carried, carried.any(), samples=samples,
                                    out_features=out_features, progress=tick, **options)
        done[sl] = True
    return out


def _sample_window(model, cond, known, mask, per_sample: bool, *, samples, out_features, progress,
                   **options) -> torch.Tensor:
    """One window. Frames carried over from the window before differ per sample, so then each sample
    is drawn with its own known frames (``sample`` takes one set of known frames for all)."""
    if not per_sample:
        edited = mask.any()
        return sample(model, cond, samples=samples, out_features=out_features, progress=progress,
                      known=known[0] if edited else None, mask=mask if edited else None, **options)
    rows = [sample(model, cond, samples=1, out_features=out_features, known=known[i], mask=mask,
                   progress=progress if i == 0 else None, **options) for i in range(samples)]
    return torch.cat(rows)
