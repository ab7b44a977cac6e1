"""Weight curves for where USD does not go: a Live Link Face style CSV and a JSON of named curves.

Rows are the shot's stage frames. The CSV follows Live Link Face's recording layout: ``Timecode``
(``HH:MM:SS:FF.mmm`` at the shot's frame rate), ``BlendShapeCount`` (61), the 52 ARKit channels
spelled and ordered as Live Link does (``EyeBlinkLeft`` ... ``TongueOut``), then ``HeadYaw``,
``HeadPitch``, ``HeadRoll`` and the six eye rotations. difface animates the eyes through the
``eyeLook*`` shapes only, so the eye rotation columns are 0.
"""
from __future__ import annotations

import csv
import io
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from difface_usd.assets.arkit import ARKIT_NAMES
from difface_usd.blendshapes.names import livelink_name

HEAD_COLUMNS = ("HeadYaw", "HeadPitch", "HeadRoll")
EYE_COLUMNS = ("LeftEyeYaw", "LeftEyePitch", "LeftEyeRoll", "RightEyeYaw", "RightEyePitch", "RightEyeRoll")
LIVELINK_COLUMNS = tuple(livelink_name(n) for n in ARKIT_NAMES) + HEAD_COLUMNS + EYE_COLUMNS


@dataclass(frozen=True)
class Curves:
    """One take's curves on stage frames: ARKit weights and, when there is a head, its rotation."""

    times: np.ndarray                    # [N] stage time codes
    fps: float                           # the stage's timeCodesPerSecond
    weights: np.ndarray                  # [N, 52] in ARKIT_NAMES order, [0, 1]
    head_ypr: np.ndarray | None = None   # [N, 3] yaw, pitch, roll in radians

    def __post_init__(self):
        if self.weights.shape != (len(self.times), len(ARKIT_NAMES)):
            raise ValueError(f"weights {self.weights.shape} must be [{len(self.times)}, {len(ARKIT_NAMES)}]")
        if not np.isfinite(self.weights).all() or (self.head_ypr is not None and not np.isfinite(self.head_ypr).all()):
            raise ValueError("curves must be finite")


def head_yaw_pitch_roll(quats_wxyz: np.ndarray) -> np.ndarray:
    """Yaw (about +Y), pitch (about +X), roll (about +Z), intrinsic Y-X-Z, radians, for [N, 4] (w, x, y, z)."""
    q = np.asarray(quats_wxyz, np.float64)
    return Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_euler("YXZ")


def timecode(time_code: float, fps: float) -> str:
    """``HH:MM:SS:FF.mmm`` of a stage time code (frames counted from time code 0 at ``fps``)."""
    rate = max(1, int(round(fps)))
    whole = int(np.floor(time_code))
    sub = int(round((time_code - whole) * 1000))
    frames, seconds = whole % rate, whole // rate
    return f"{seconds // 3600:02d}:{seconds // 60 % 60:02d}:{seconds % 60:02d}:{frames:02d}.{sub:03d}"


def livelink_csv(curves: Curves) -> str:
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(("Timecode", "BlendShapeCount") + LIVELINK_COLUMNS)
    head = curves.head_ypr if curves.head_ypr is not None else np.zeros((len(curves.times), 3))
    eyes = np.zeros(len(EYE_COLUMNS))
    for t, w, h in zip(curves.times, curves.weights, head):
        values = np.concatenate([w, h, eyes])
        writer.writerow([timecode(float(t), curves.fps), len(LIVELINK_COLUMNS)] + [f"{v:.6g}" for v in values])
    return out.getvalue()


def curves_json(curves: Curves, source: dict) -> dict:
    """Named curves: ``{"fps", "timeCodes", "blendShapes": {arkit: [...]}, "head": {"yaw": ...}, "source"}``."""
    data = {
        "fps": curves.fps,
        "timeCodes": [float(t) for t in curves.times],
        "blendShapes": {name: [round(float(v), 6) for v in curves.weights[:, i]] for i, name in enumerate(ARKIT_NAMES)},
        "source": source,
    }
    if curves.head_ypr is not None:
        data["head"] = {"units": "radians", "order": "intrinsic YXZ (yaw about +Y, pitch +X, roll +Z)",
                        **{k: [round(float(v), 6) for v in curves.head_ypr[:, i]]
                           for i, k in enumerate(("yaw", "pitch", "roll"))}}
    return data
