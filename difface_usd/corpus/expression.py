"""Non-speech face channels: blinks, gaze shifts and brow raises that follow prosody."""
from __future__ import annotations

import numpy as np

from difface_usd.assets.arkit import ARKIT_INDEX
from difface_usd.corpus.style import SpeakingStyle

BLINK_CLOSE_S, BLINK_OPEN_S = 0.08, 0.16


def _bump(t: np.ndarray, at: float, rise: float, fall: float) -> np.ndarray:
    """0 -> 1 -> 0: a smooth rise over ``rise`` seconds up to ``at``, then a slower fall."""
    up = np.clip((t - (at - rise)) / rise, 0, 1)
    down = np.clip(1 - (t - at) / fall, 0, 1)
    shape = np.where(t <= at, up, down)
    return 0.5 - 0.5 * np.cos(np.pi * shape)


def add_blinks(weights: np.ndarray, t: np.ndarray, style: SpeakingStyle, rng: np.random.Generator) -> None:
    if len(t) == 0:
        return
    at = float(rng.uniform(0.2, 2.0))
    blink = np.zeros(len(t))
    while at < t[-1]:
        depth = float(rng.uniform(0.85, 1.0))
        blink = np.maximum(blink, depth * _bump(t, at, BLINK_CLOSE_S, BLINK_OPEN_S))
        at += float(rng.exponential(60.0 / style.blink_per_min)) + 0.4
    for side, gain in (("Left", 1.0), ("Right", float(rng.uniform(0.92, 1.0)))):
        weights[:, ARKIT_INDEX["eyeBlink" + side]] = np.maximum(weights[:, ARKIT_INDEX["eyeBlink" + side]], blink * gain)


def add_gaze(weights: np.ndarray, t: np.ndarray, rng: np.random.Generator) -> None:
    """Small fixations that change every 0.6-2.5 s with ~60 ms saccades (both eyes together)."""
    if len(t) == 0:
        return
    x = np.zeros(len(t))
    y = np.zeros(len(t))
    at, gx, gy = 0.0, 0.0, 0.0
    while at < t[-1]:
        nx, ny = float(rng.normal(0, 0.08)), float(rng.normal(0, 0.06))
        ramp = np.clip((t - at) / 0.06, 0, 1)
        x = np.where(t >= at, gx + (nx - gx) * ramp, x)
        y = np.where(t >= at, gy + (ny - gy) * ramp, y)
        gx, gy = nx, ny
        at += float(rng.uniform(0.6, 2.5))
    right, left = np.clip(x, 0, None), np.clip(-x, 0, None)   # gaze to the face's right / left
    up, down = np.clip(y, 0, None), np.clip(-y, 0, None)
    for side in ("Left", "Right"):
        weights[:, ARKIT_INDEX["eyeLookUp" + side]] = up
        weights[:, ARKIT_INDEX["eyeLookDown" + side]] = down
    weights[:, ARKIT_INDEX["eyeLookOutLeft"]] = left
    weights[:, ARKIT_INDEX["eyeLookInRight"]] = left
    weights[:, ARKIT_INDEX["eyeLookInLeft"]] = right
    weights[:, ARKIT_INDEX["eyeLookOutRight"]] = right


def add_brows(weights: np.ndarray, t: np.ndarray, pitch_z: np.ndarray, loud_z: np.ndarray,
              style: SpeakingStyle, rng: np.random.Generator) -> None:
    """Brows rise on prosodic peaks (high pitch while loud), scaled by the actor's brow activity."""
    drive = np.clip(0.6 * pitch_z + 0.4 * loud_z - 0.8, 0, None)
    kernel = np.hanning(9)
    drive = np.convolve(drive, kernel / kernel.sum(), mode="same")
    raise_ = np.clip(style.brow_activity * 0.25 * drive, 0, 0.6)
    inner = float(rng.uniform(0.5, 1.0))
    weights[:, ARKIT_INDEX["browInnerUp"]] = raise_ * inner
    for side in ("Left", "Right"):
        weights[:, ARKIT_INDEX["browOuterUp" + side]] = raise_ * (1 + (style.asymmetry if side == "Left" else -style.asymmetry))
    # a resting smile lifts the cheeks a little
    for side in ("Left", "Right"):
        weights[:, ARKIT_INDEX["cheekSquint" + side]] = 0.3 * weights[:, ARKIT_INDEX["mouthSmile" + side]]
