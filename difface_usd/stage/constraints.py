"""Edit plans <-> model frames: what the engine must keep, and the exact paste afterwards.

The engine in-paints at its own frame rate, so kept stage frames and keyframes are resampled to
known model frames for it. Its output is resampled back and then overwritten on every kept stage
frame (with the current animation, bit for bit) and every keyframe (with the key's value).
"""
from __future__ import annotations

import numpy as np

from difface_usd.stage.edits import PartPlan
from difface_usd.stage.rotation import axis_angle_to_quat, quat_to_axis_angle
from difface_usd.stage.timing import ShotTiming, model_frames_touching, resample_frames, resample_rotations


def _known(plan: PartPlan, shot: ShotTiming, fps: float, n_model: int, resampled: np.ndarray,
           to_model) -> tuple[np.ndarray, np.ndarray]:
    mask = ~model_frames_touching(plan.regenerate, shot.tcps, fps, n_model)
    values = resampled
    for frame, value in plan.keys.items():
        j = min(int(round(frame / shot.tcps * fps)), n_model - 1)
        values[j] = to_model(value)
        mask[j] = True
    return values, mask


def face_known(plan: PartPlan, shot: ShotTiming, fps: float, n_model: int, rest: np.ndarray):
    """(values [F, V, 3], mask [F]) for ``Edits.face_values``/``face_mask``."""
    current = plan.current if plan.current is not None else np.broadcast_to(rest, (shot.n_frames, *rest.shape))
    resampled = resample_frames(current, shot.tcps, fps, n_model).astype(np.float32)
    return _known(plan, shot, fps, n_model, resampled=resampled, to_model=lambda v: v)


def head_known(plan: PartPlan, shot: ShotTiming, fps: float, n_model: int):
    """(values [F, 3] axis-angle, mask [F]) for ``Edits.head_values``/``head_mask``."""
    if plan.current is None:
        resampled = np.zeros((n_model, 3), np.float32)
    else:
        resampled = quat_to_axis_angle(resample_rotations(plan.current, shot.tcps, fps, n_model)).astype(np.float32)
    return _known(plan, shot, fps, n_model, resampled=resampled,
                  to_model=lambda q: quat_to_axis_angle(q).astype(np.float32))


def paste(result: np.ndarray, plan: PartPlan | None) -> np.ndarray:
    """``result [S, N, ...]`` on stage frames with kept frames and keyframes restored exactly."""
    if plan is None:
        return result
    out = result.copy()
    if plan.current is not None:
        keep = ~plan.regenerate
        out[:, keep] = plan.current[keep].astype(out.dtype)
    for frame, value in plan.keys.items():
        out[:, frame] = value
    return out


def pasted_frames(plan: PartPlan | None) -> list[int]:
    """The frame ids ``paste`` restores exactly, sorted: the keys, and the kept frames where the
    plan has current values (what later steps must leave alone, e.g. the fold guard)."""
    if plan is None:
        return []
    fixed = set(plan.keys)
    if plan.current is not None:
        fixed |= set(np.flatnonzero(~plan.regenerate).tolist())
    return sorted(fixed)


def face_on_stage(face: np.ndarray, fps: float, shot: ShotTiming) -> np.ndarray:
    """Engine face output ``[S, F, V, 3]`` resampled onto the shot's frames."""
    return np.stack([resample_frames(s, fps, shot.tcps, shot.n_frames) for s in face]).astype(np.float32)


def head_on_stage(head: np.ndarray, fps: float, shot: ShotTiming) -> np.ndarray:
    """Engine head output ``[S, F, 3]`` axis-angle as quaternions ``[S, N, 4]`` on the shot's frames."""
    return np.stack([resample_rotations(axis_angle_to_quat(s), fps, shot.tcps, shot.n_frames)
                     for s in head]).astype(np.float32)
