"""Process-time support for bound characters (``DiffaceBindingAPI`` meshes), called from pipeline.py.

A bound mesh is synthesized on the model's own template and carried onto the character through
its binding. Keyframes and kept frames are authored in the character's points: they are mapped
into template space for the engine, and after the transfer each keyframe's remaining difference
is spread to its neighbours (raised cosine) and the keys and kept frames pasted exactly, so every
edit is met bit for bit on the character. Between the two, the fold guard (``characters.folds``)
changes the few frames where a character triangle comes near folding. Meshes without a binding
pass through unchanged.
"""
from __future__ import annotations

import numpy as np

from difface_usd.characters.folds import FoldGuard
from difface_usd.characters.template import template_hash
from difface_usd.errors import TopologyError
from difface_usd.polygons import fan_triangles
from difface_usd.stage.constraints import pasted_frames
from difface_usd.stage.rotation import in_axes, model_to_head_axes

KEY_BLEND_SECONDS = 0.2     # how far a keyframe's transfer residual is spread on either side


def attach_bindings(stage, plans) -> None:
    """Read each face target's binding into ``plan.binding``; give a bound character's head the
    binding's derived pivot (in the head prim's space) unless the head authors ``difface:pivot``,
    and the turn from the model's axes into the head prim's (``plan.head_axes``)."""
    from pxr import Usd, UsdGeom

    from difface_usd.stage import names
    from difface_usd.stage.binding import read_binding

    cache = UsdGeom.XformCache(Usd.TimeCode.Default())
    for plan in plans:
        face = plan.target.face
        if face is None:
            continue
        plan.binding = read_binding(stage.GetPrimAtPath(face.path))
        head = plan.target.head
        if plan.binding is None or head is None:
            continue
        head_prim = stage.GetPrimAtPath(head.path)
        relative, _ = cache.ComputeRelativeTransform(stage.GetPrimAtPath(face.path), head_prim)
        if not head_prim.GetAttribute(names.PIVOT).HasAuthoredValue():
            pivot = relative.Transform(tuple(float(v) for v in plan.binding.pivot))
            head.pivot = np.asarray(pivot, dtype=np.float32)
        plan.head_axes = model_to_head_axes(np.asarray(relative)[:3, :3], plan.binding.similarity.rotation)


def head_to_stage(plan, head: np.ndarray) -> np.ndarray:
    """Engine head output ``[..., 3]`` axis-angle in the model's axes -> the head prim's axes."""
    if plan.head_axes is None:
        return head
    return in_axes(head, plan.head_axes).astype(np.asarray(head).dtype)


def head_to_engine(plan, values: np.ndarray) -> np.ndarray:
    """Known head values ``[F, 3]`` axis-angle in the head prim's axes -> the model's."""
    if plan.head_axes is None:
        return values
    return in_axes(values, plan.head_axes.T).astype(np.asarray(values).dtype)


def check_bound(plan, face_model) -> None:
    """A bound mesh needs a face model whose template is the one the binding was fitted to."""
    if face_model is None:
        return
    if template_hash(face_model.template) != plan.binding.template_hash:
        raise TopologyError(f"{plan.target.face.path}: is bound to the shipped template, but the face model "
                            f"{face_model.path} uses another one; bind the mesh against that model")


def engine_template(plan) -> np.ndarray | None:
    """The template the engine animates: the mesh's rest pose, or the model's own for a bound mesh."""
    face = plan.target.face
    return None if face is None or plan.binding is not None else face.rest


def to_engine(plan, values: np.ndarray) -> np.ndarray:
    """Known face values ``[F, V, 3]`` in the mesh's points -> the engine's template points."""
    return values if plan.binding is None else plan.binding.to_template(values)


def from_engine(plan, face: np.ndarray) -> np.ndarray:
    """Engine face output ``[S, F, Vt, 3]`` -> the mesh's points ``[S, F, V, 3]``."""
    return face if plan.binding is None else plan.binding.transfer(face)


def _key_radius(tcps: float) -> float:
    """Frames a face keyframe's residual reaches (at least one)."""
    return max(1.0, KEY_BLEND_SECONDS * tcps)


def blend_keys(result: np.ndarray, plan, tcps: float) -> np.ndarray:
    """``result [S, N, V, 3]`` with each keyframe's residual spread over its neighbours (raised
    cosine, exact at the key); the exact paste of keys and kept frames follows in ``paste``."""
    part = plan.face
    if plan.binding is None or part is None or not part.keys:
        return result
    out = result.astype(np.float64)
    radius = _key_radius(tcps)
    frames = np.arange(result.shape[1])
    for frame, value in sorted(part.keys.items()):
        weight = np.where(np.abs(frames - frame) < radius,
                          0.5 * (1 + np.cos(np.pi * np.minimum(np.abs(frames - frame), radius) / radius)), 0.0)
        residual = np.asarray(value, np.float64) - out[:, frame]           # [S, V, 3]
        out += weight[None, :, None, None] * residual[:, None]
    return out.astype(result.dtype)


def guard_folds(result: np.ndarray, plan, shot) -> tuple[np.ndarray, dict | None]:
    """``result [S, N, V, 3]`` of a bound mesh with the fold guard applied to each sample, keys
    and kept frames left as they are; and what it did for the result's provenance (the stage time
    codes it changed in any sample, those still breaking the rule, the largest change in mesh
    units). None for a mesh without a binding."""
    face, part = plan.target.face, plan.face
    if plan.binding is None or face is None:
        return result, None
    guard = FoldGuard.for_binding(plan.binding, fan_triangles(face.face_counts, face.face_indices))
    fixed = pasted_frames(part)
    ease = _key_radius(shot.tcps)                        # as the keys are eased in (blend_keys)
    # ``result`` is the pipeline's own array (face_on_stage stacks a new one): guarded in place
    runs = [guard.apply(sample, fixed=fixed, ease=ease, in_place=True) for sample in result]
    times = shot.times
    record = {"frames": times[sorted({f for r in runs for f in r.frames})],           # float arrays: double[]
              "unresolved": times[sorted({f for r in runs for f in r.unresolved})],   # in the layer, empty too
              "maxChange": float(np.float32(max(r.max_change for r in runs)))}
    return result, record
