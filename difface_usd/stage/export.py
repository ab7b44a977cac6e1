"""``difface export``: a take's ARKit curves read from the composed stage.

Weights come from the result's SkelAnimation when there is one (output ``blendShapes`` or
``both``), mapped back to ARKit names through the rig's matching; for a points-only result they
are solved on export from the composed points (on the mesh's own rig, else on the default head's
targets when the mesh is the default head). Head rotation is the composed
``xformOp:orient:difface`` of the DiffaceHeadAPI prim above the mesh.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pxr import Sdf, Usd, UsdGeom, UsdSkel

from difface_usd.assets import ARKIT_INDEX, ARKIT_NAMES
from difface_usd.assets.healing import healed_head
from difface_usd.blendshapes.exports import Curves, head_yaw_pitch_roll
from difface_usd.blendshapes.solver import WeightSolver
from difface_usd.errors import StageError
from difface_usd.stage import names
from difface_usd.stage.current import current_orient
from difface_usd.stage.request import api_prims, target_prims
from difface_usd.stage.skel import RigError, bound_animation, read_rig, rig_matching
from difface_usd.stage.timing import ShotTiming
from difface_usd.topology import same_order


@dataclass(frozen=True)
class TakeCurves:
    mesh: str
    take: int
    source: str             # "animation" (read) or "points" (solved on export)
    curves: Curves


def select_take(stage: Usd.Stage, host: Usd.Prim, take: int | None) -> int:
    """Select variant ``sample<take>`` of the result on ``host`` in the session layer (stage files untouched)."""
    vset = host.GetVariantSets().GetVariantSet(names.VARIANT_SET) if host.HasVariantSets() else None
    choices = vset.GetVariantNames() if vset and vset.IsValid() else []
    if take is None:
        current = vset.GetVariantSelection() if choices else ""
        return int(current.removeprefix("sample")) if current.startswith("sample") else 0
    if not choices:
        if take != 0:
            raise StageError(f"{host.GetPath()}: has one take only (no {names.VARIANT_SET} variants); --take {take}")
        return 0
    wanted = names.variant_name(take)
    if wanted not in choices:
        raise StageError(f"{host.GetPath()}: no take {take} (variants {', '.join(choices)})")
    with Usd.EditContext(stage, stage.GetSessionLayer()):
        vset.SetVariantSelection(wanted)
    return take


def _arkit_weights(shape_names: list[str], values: np.ndarray, channel_of: dict[str, str]) -> np.ndarray:
    out = np.zeros((len(values), len(ARKIT_NAMES)), np.float32)
    for k, name in enumerate(shape_names):
        if name in channel_of:
            out[:, ARKIT_INDEX[channel_of[name]]] = values[:, k]
    return out


def _animation(stage: Usd.Stage, mesh: Usd.Prim, host: Usd.Prim):
    try:
        rig = read_rig(mesh)
    except RigError:
        return None, None
    anim = bound_animation(stage, rig) or UsdSkel.Animation(host.GetChild(names.ANIMATION))
    return (anim if anim else None), rig


def _from_animation(mesh: Usd.Prim, anim: UsdSkel.Animation, rig) -> tuple[np.ndarray, np.ndarray]:
    attr = anim.GetBlendShapeWeightsAttr()
    times = np.array(attr.GetTimeSamples(), np.float64)
    shape_names = [str(n) for n in anim.GetBlendShapesAttr().Get()]
    values = np.array([np.asarray(attr.Get(t), np.float32) for t in times]).reshape(len(times), len(shape_names))
    return times, _arkit_weights(shape_names, values, rig_matching(mesh, rig).channel_of)


def _solve_points(stage: Usd.Stage, mesh: Usd.Prim) -> tuple[np.ndarray, np.ndarray]:
    points = UsdGeom.Mesh(mesh).GetPointsAttr()
    times = np.array(points.GetTimeSamples(), np.float64)
    if not len(times):
        raise StageError(f"{mesh.GetPath()}: has neither a blendshape animation nor animated points to export")
    rest = np.asarray(points.Get(Usd.TimeCode.Default()), np.float32)
    cache = np.stack([np.asarray(points.Get(t), np.float32) for t in times])
    try:
        rig = read_rig(mesh)
    except RigError:
        rig = None
    if rig is not None:
        matching = rig_matching(mesh, rig)
        driven = list(matching.driven_targets)
        basis = rig.offsets(stage, len(rest))[[rig.targets.index(t) for t in driven]]
        weights = WeightSolver(basis, rest).solve(cache)
        return times, _arkit_weights(driven, weights, matching.channel_of)
    head = healed_head()
    if not same_order(head.points, rest):
        raise RigError(f"{mesh.GetPath()}: points-only result on a mesh with no ARKit rig and not the default head; "
                       "rig it (difface rig) to export weights")
    return times, WeightSolver(head.basis(), rest).solve(cache)


def export_curves(stage: Usd.Stage, *, prim: str | None = None, take: int | None = None) -> TakeCurves:
    """The ARKit curves of one DiffaceFaceAPI mesh (``prim``, or the only one) in take ``take``."""
    faces, heads, problems = api_prims(stage)
    if problems:
        raise StageError(problems[0])
    pairs = [(f, h) for f, h in target_prims(faces, heads) if f is not None]
    if prim is not None:
        pairs = [(f, h) for f, h in pairs if f.GetPath() == Sdf.Path(prim)]
    if len(pairs) != 1:
        where = prim or stage.GetRootLayer().identifier
        raise StageError(f"{where}: export needs one {names.FACE_API} mesh, found {len(pairs)}"
                         f"{'; pick one with --prim' if len(pairs) > 1 else ''}")
    mesh, head = pairs[0]
    host = head if head is not None else mesh
    chosen = select_take(stage, host, take)
    anim, rig = _animation(stage, mesh, host)
    if anim is not None:
        times, weights = _from_animation(mesh, anim, rig)
        source = "animation"
    else:
        times, weights = _solve_points(stage, mesh)
        source = "points"
    ypr = None
    if head is not None:
        quats = current_orient(head, ShotTiming(float(times[0]), len(times), stage.GetTimeCodesPerSecond()))
        ypr = head_yaw_pitch_roll(quats) if quats is not None else None
    curves = Curves(times=times, fps=float(stage.GetTimeCodesPerSecond()), weights=weights, head_ypr=ypr)
    return TakeCurves(mesh=str(mesh.GetPath()), take=chosen, source=source, curves=curves)
