"""Procedural speech rig: phone timeline -> ARKit blendshape weights [F, 52] at ``fps``.

Coarticulation follows Cohen & Massaro: every phone has a dominance function over time and each
channel is the dominance-weighted mean of the phone targets. Dominance is flat over the phone and
falls off as exp(-(d/spread)^2) before (anticipation) and after (carry-over) it. Averaging alone
would smear short closures away, so bilabials are then enforced: over each p/b/m the lips are
blended to a closed pose with a smooth plateau mask, which guarantees the closure is reached.
"""
from __future__ import annotations

import numpy as np

from difface_usd.assets.arkit import ARKIT_INDEX, ARKIT_NAMES
from difface_usd.corpus.style import SpeakingStyle
from difface_usd.corpus.visemes import VISEMES

PAIRED = ("mouthSmile", "mouthPress", "mouthStretch", "mouthLowerDown", "mouthUpperUp", "mouthFrown",
          "mouthDimple", "eyeBlink", "cheekSquint", "browOuterUp", "browDown", "eyeSquint")
SPEECH_CHANNELS = ("jawOpen", "mouthClose", "mouthFunnel", "mouthPucker", "mouthRollLower", "mouthRollUpper",
                   "mouthShrugUpper", "mouthShrugLower", "tongueOut", "mouthSmile", "mouthPress", "mouthStretch",
                   "mouthLowerDown", "mouthUpperUp")
_WIDE = {"mouthStretch", "mouthSmile"}
_ROUND = {"mouthPucker", "mouthFunnel"}
CLOSURE_RAMP_S = 0.035   # lips travel to/from contact in about one frame either side


def frame_times(n_frames: int, fps: float) -> np.ndarray:
    return np.arange(n_frames, dtype=np.float64) / fps


def n_frames_for(duration_s: float, fps: float) -> int:
    return int(round(duration_s * fps))


def _dominance(t: np.ndarray, start: float, end: float, alpha: float, lead: float, lag: float) -> np.ndarray:
    before = np.clip(start - t, 0.0, None) / lead
    after = np.clip(t - end, 0.0, None) / lag
    return alpha * np.exp(-(before ** 2) - (after ** 2))


def _plateau(t: np.ndarray, start: float, end: float, ramp: float) -> np.ndarray:
    """1 on [start, end], raised-cosine ramps of width ``ramp`` outside."""
    d = np.maximum(start - t, t - end)
    return np.where(d <= 0, 1.0, np.where(d >= ramp, 0.0, 0.5 + 0.5 * np.cos(np.pi * np.clip(d, 0, ramp) / ramp)))


def _side_gain(style: SpeakingStyle) -> dict[str, float]:
    return {"Left": 1.0 + style.asymmetry, "Right": 1.0 - style.asymmetry}


def _put(weights: np.ndarray, channel: str, values: np.ndarray, style: SpeakingStyle) -> None:
    """Write a channel; paired shapes go to Left and Right with the actor's asymmetry."""
    targets = [(channel + side, gain) for side, gain in _side_gain(style).items()] if channel in PAIRED \
        else [(channel, 1.0)]
    for name, gain in targets:
        weights[:, ARKIT_INDEX[name]] = values * gain


def speech_weights(phones, n_frames: int, fps: float, style: SpeakingStyle,
                   rng: np.random.Generator) -> np.ndarray:
    """Lips, jaw and tongue for a phone timeline ``[(label, start_s, end_s), ...]``."""
    t = frame_times(n_frames, fps) + style.visual_lead_s
    channels = {c: np.zeros(n_frames) for c in SPEECH_CHANNELS}
    total = np.full(n_frames, 1e-4)                 # a faint rest pose keeps empty stretches defined
    for label, start, end in phones:
        viseme = VISEMES[label]
        d = _dominance(t, start, end, alpha=viseme.alpha,
                       lead=style.anticipation_s * viseme.spread, lag=style.carryover_s * viseme.spread)
        total += d
        jitter = float(np.exp(rng.normal(0.0, style.target_jitter)))
        for channel, value in viseme.targets.items():
            scale = style.amplitude * jitter
            if channel == "jawOpen":
                scale *= style.jaw
            elif channel in _WIDE:
                scale *= style.width
            elif channel in _ROUND:
                scale /= style.width
            channels[channel] += d * value * scale
    for channel in channels:
        channels[channel] /= total

    # bilabial closure is a constraint, not a preference
    closed = np.zeros(n_frames)
    for label, start, end in phones:
        if VISEMES[label].closure:
            mid = 0.5 * (start + end)
            half = max(0.5 * (end - start), 0.5 / fps)   # at least one frame at full contact
            closed = np.maximum(closed, _plateau(t, mid - half, mid + half, CLOSURE_RAMP_S))
    lips_apart = ("jawOpen", "mouthLowerDown", "mouthUpperUp", "mouthFunnel", "tongueOut", "mouthRollLower")
    for channel in lips_apart:
        rest = 0.03 if channel == "jawOpen" else 0.0
        channels[channel] = (1 - closed) * channels[channel] + closed * rest * style.jaw
    channels["mouthClose"] = (1 - closed) * channels["mouthClose"] + closed * channels["jawOpen"]
    channels["mouthPress"] += closed * style.press_bias
    channels["mouthSmile"] += style.smile_bias

    weights = np.zeros((n_frames, len(ARKIT_NAMES)))
    for channel, values in channels.items():
        _put(weights, channel, values, style)
    return weights
