"""Stage time <-> model frames (numpy).

The engine samples at its own frame rate (``fps``, 30 for the shipped models); a shot lives on the
stage's frames (``timeCodesPerSecond``). Frame ``k`` of a shot is stage time ``start + k`` and
``k / tcps`` seconds into the shot; model frame ``j`` is ``j / fps`` seconds into it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from difface_usd.stage.rotation import nlerp


@dataclass(frozen=True)
class ShotTiming:
    """The frames a result covers: ``n_frames`` stage frames from time code ``start``."""

    start: float
    n_frames: int
    tcps: float

    @property
    def end(self) -> float:
        return self.start + self.n_frames - 1

    @property
    def times(self) -> np.ndarray:
        return self.start + np.arange(self.n_frames, dtype=np.float64)

    def frame_of(self, time: float, tolerance: float = 1e-6) -> int | None:
        """Index of the shot frame at stage ``time``, or None when it is off the grid or outside."""
        if not np.isfinite(time - self.start):
            return None
        k = round(time - self.start)
        if abs(time - self.start - k) > tolerance or not 0 <= k < self.n_frames:
            return None
        return int(k)

    def model_frames(self, fps: float) -> int:
        return int(round(self.n_frames / self.tcps * fps))


Shot = ShotTiming   # the former name, kept for code written against it


def shot_for_duration(start: float, seconds: float, tcps: float) -> ShotTiming:
    """The stage frames covering ``seconds`` of audio that starts at stage time ``start``."""
    return ShotTiming(float(start), int(round(seconds * tcps)), float(tcps))


def _grid(n_dst: int, dst_rate: float, src_rate: float, n_src: int):
    pos = np.clip(np.arange(n_dst, dtype=np.float64) * (src_rate / dst_rate), 0.0, n_src - 1)
    i0 = np.floor(pos).astype(np.int64)
    i1 = np.minimum(i0 + 1, n_src - 1)
    return i0, i1, pos - i0


def resample_frames(values: np.ndarray, src_rate: float, dst_rate: float, n_dst: int) -> np.ndarray:
    """Linear resampling of ``values [n_src, ...]`` (time on axis 0) onto ``n_dst`` frames.

    Frames past the end hold the last value (the clip's last frame covers its last 1/rate s).
    """
    values = np.asarray(values)
    i0, i1, w = _grid(n_dst, dst_rate, src_rate, values.shape[0])
    w = w.reshape((-1,) + (1,) * (values.ndim - 1))
    out = (1.0 - w) * values[i0].astype(np.float64) + w * values[i1].astype(np.float64)
    return out.astype(values.dtype)


def resample_rotations(quats: np.ndarray, src_rate: float, dst_rate: float, n_dst: int) -> np.ndarray:
    """Quaternion counterpart of :func:`resample_frames` for ``[n_src, 4]`` (w, x, y, z)."""
    i0, i1, w = _grid(n_dst, dst_rate, src_rate, len(quats))
    return nlerp(quats[i0], quats[i1], w)


def model_frames_touching(stage_mask: np.ndarray, tcps: float, fps: float, n_model: int) -> np.ndarray:
    """Model frames whose interpolation reads any stage frame where ``stage_mask`` is True."""
    i0, i1, _ = _grid(n_model, fps, tcps, len(stage_mask))
    return stage_mask[i0] | stage_mask[i1]
