"""Reading UsdSkel blendshape rigs: a mesh's targets, its skeleton, the animation bound to it.

Everything here goes through UsdSkel's own schema classes on the composed stage. ``rig_problems``
lists what is wrong with a rig (one message per problem, naming the prim); ``read_rig`` raises the
first of them, so processing and ``difface validate`` cannot disagree.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pxr import Usd, UsdSkel

from difface_usd.blendshapes.names import Matching, NameMap, load_name_map, match_targets
from difface_usd.errors import DiffaceError
from difface_usd.stage import names
from difface_usd.stage.audio import anchored_asset_path
from difface_usd.stage.tokens import allowed_tokens, check_token


class RigError(DiffaceError):
    """A blendshape rig is missing, incomplete or cannot take the weights."""


POINTS, BLENDSHAPES, BOTH = "points", "blendShapes", "both"


def output_tokens() -> list[str]:
    """``difface:output``'s allowedTokens, read from the schema registry (the schema is the one source)."""
    return list(allowed_tokens(names.FACE_API, names.OUTPUT))


def check_output_mode(value: str, where: str) -> str:
    return check_token(value, schema=names.FACE_API, prop=names.OUTPUT, where=f"{where}: {names.OUTPUT}",
                       error=RigError)


def read_output_mode(prim: Usd.Prim) -> str:
    attr = prim.GetAttribute(names.OUTPUT)
    value = str(attr.Get()) if attr and attr.Get() is not None else POINTS
    return check_output_mode(value, str(prim.GetPath()))


def weights_only(prim: Usd.Prim) -> bool:
    """True when ``prim`` outputs blendshape weights only (its topology may then differ from the model's)."""
    try:
        return read_output_mode(prim) == BLENDSHAPES
    except DiffaceError:
        return False            # reported by skel_problems


def read_name_map(prim: Usd.Prim) -> NameMap | None:
    attr = prim.GetAttribute(names.NAME_MAP)
    if not attr or not attr.HasAuthoredValue() or not attr.Get().path:
        return None
    resolved = attr.Get().resolvedPath
    if not resolved:
        raise RigError(f"{anchored_asset_path(attr)}: name map not found ({names.NAME_MAP} of {prim.GetPath()})")
    return load_name_map(resolved)


@dataclass
class Rig:
    """A mesh's blendshape rig as UsdSkel composes it."""

    mesh: str
    targets: tuple[str, ...]            # skel:blendShapes, in the mesh's order
    target_paths: tuple[str, ...]
    skeleton: str
    skel_root: str
    joints: tuple[str, ...]

    def offsets(self, stage: Usd.Stage, n_points: int) -> np.ndarray:
        """Dense target offsets [K, n_points, 3] (sparse pointIndices expanded)."""
        dense = np.zeros((len(self.targets), n_points, 3), np.float32)
        for k, path in enumerate(self.target_paths):
            shape = UsdSkel.BlendShape(stage.GetPrimAtPath(path))
            offsets = np.asarray(shape.GetOffsetsAttr().Get(), np.float32)
            indices = shape.GetPointIndicesAttr().Get()
            dense[k, np.asarray(indices) if indices else slice(None)] = offsets
        return dense


def _target_problems(stage: Usd.Stage, mesh: Usd.Prim, shape_names: list[str], paths: list) -> list[str]:
    where = mesh.GetPath()
    if len(shape_names) != len(paths):
        return [f"{where}: skel:blendShapes has {len(shape_names)} names but skel:blendShapeTargets {len(paths)} targets"]
    if len(set(shape_names)) != len(shape_names):
        return [f"{where}: skel:blendShapes repeats names"]
    n_points = len(mesh.GetAttribute("points").Get() or [])
    problems = []
    for name, path in zip(shape_names, paths):
        shape = UsdSkel.BlendShape(stage.GetPrimAtPath(path))
        if not shape:
            problems.append(f"{path}: blendshape target {name} of {where} is not a BlendShape prim")
            continue
        offsets = shape.GetOffsetsAttr().Get()
        indices = shape.GetPointIndicesAttr().Get()
        count = len(indices) if indices else n_points
        if offsets is None or len(offsets) != count:
            problems.append(f"{path}: {len(offsets or [])} offsets for {count} points")
        elif indices and (min(indices) < 0 or max(indices) >= n_points):
            problems.append(f"{path}: pointIndices reach outside the mesh's {n_points} points")
    return problems


def rig_problems(mesh: Usd.Prim) -> list[str]:
    """Everything that keeps ``mesh`` from taking blendshape weights; [] for a sound rig."""
    stage, where = mesh.GetStage(), mesh.GetPath()
    binding = UsdSkel.BindingAPI(mesh)
    shape_names = binding.GetBlendShapesAttr().Get() if mesh.HasAPI(UsdSkel.BindingAPI) else None
    if not shape_names:
        return [f"{where}: has no UsdSkel blendshapes (skel:blendShapes); make them with `difface rig ASSET`"]
    problems = _target_problems(stage, mesh, list(shape_names), binding.GetBlendShapeTargetsRel().GetForwardedTargets())
    root = UsdSkel.Root.Find(mesh)
    skeleton = binding.GetInheritedSkeleton()
    if not root:
        problems.append(f"{where}: no SkelRoot above the mesh, so UsdSkel ignores its blendshapes")
    if not skeleton:
        problems.append(f"{where}: no skeleton bound (skel:skeleton on the mesh or an ancestor)")
    elif root and not skeleton.GetPath().HasPrefix(root.GetPath()):
        problems.append(f"{skeleton.GetPath()}: the skeleton of {where} lies outside its SkelRoot {root.GetPath()}")
    return problems


def read_rig(mesh: Usd.Prim) -> Rig:
    problems = rig_problems(mesh)
    if problems:
        raise RigError(problems[0])
    binding = UsdSkel.BindingAPI(mesh)
    skeleton = binding.GetInheritedSkeleton()
    return Rig(mesh=str(mesh.GetPath()),
               targets=tuple(str(n) for n in binding.GetBlendShapesAttr().Get()),
               target_paths=tuple(str(p) for p in binding.GetBlendShapeTargetsRel().GetForwardedTargets()),
               skeleton=str(skeleton.GetPath()), skel_root=str(UsdSkel.Root.Find(mesh).GetPath()),
               joints=tuple(str(j) for j in skeleton.GetJointsAttr().Get() or []))


def rig_matching(mesh: Usd.Prim, rig: Rig) -> Matching:
    return match_targets(rig.targets, read_name_map(mesh), where=rig.mesh)


def bound_animation(stage: Usd.Stage, rig: Rig) -> UsdSkel.Animation | None:
    """The SkelAnimation the rig's skeleton is bound to, if any."""
    query = UsdSkel.Cache().GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath(rig.skeleton)))
    anim = query.GetAnimQuery() if query else None
    return UsdSkel.Animation(anim.GetPrim()) if anim else None


def animation_problems(stage: Usd.Stage, rig: Rig) -> list[str]:
    """A bound animation must be a SkelAnimation whose weights fit its blendShapes and the rig's names."""
    skel = stage.GetPrimAtPath(rig.skeleton)
    targets = UsdSkel.BindingAPI(skel).GetAnimationSourceRel().GetForwardedTargets() \
        if skel.HasAPI(UsdSkel.BindingAPI) else []
    if not targets:
        return []
    anim = UsdSkel.Animation(stage.GetPrimAtPath(targets[0]))
    if not anim:
        return [f"{rig.skeleton}: skel:animationSource {targets[0]} is not a SkelAnimation"]
    shape_names = [str(n) for n in anim.GetBlendShapesAttr().Get() or []]
    problems = [f"{anim.GetPath()}: blendShapes {n} is not a blendshape of {rig.mesh}"
                for n in shape_names if n not in rig.targets]
    weights = anim.GetBlendShapeWeightsAttr()
    for t in (weights.GetTimeSamples() or [Usd.TimeCode.Default()])[:1] + (weights.GetTimeSamples() or [])[-1:]:
        value = weights.Get(t)
        if value is not None and len(value) != len(shape_names):
            problems.append(f"{anim.GetPath()}: {len(value)} blendShapeWeights at time {t} for "
                            f"{len(shape_names)} blendShapes")
            break
    return problems


def skel_problems(stage: Usd.Stage) -> tuple[list[str], list[str]]:
    """(errors, warnings) of every blendshape rig on ``stage``: each mesh that has UsdSkel
    blendshapes, and each DiffaceFaceAPI mesh whose ``difface:output`` needs them."""
    errors: list[str] = []
    warnings: list[str] = []
    for prim in stage.Traverse():
        wants = False
        if prim.HasAPI(names.FACE_API):
            try:
                wants = read_output_mode(prim) != POINTS
            except DiffaceError as exc:
                errors.append(str(exc))
                continue
        has = prim.HasAPI(UsdSkel.BindingAPI) and bool(UsdSkel.BindingAPI(prim).GetBlendShapesAttr().Get())
        if not (wants or has):
            continue
        problems = rig_problems(prim)
        if problems:
            errors += problems
            continue
        rig = read_rig(prim)
        errors += animation_problems(stage, rig)
        if not prim.HasAPI(names.FACE_API):
            continue
        try:
            matching = rig_matching(prim, rig)
        except DiffaceError as exc:
            errors.append(str(exc))
            continue
        if matching.unmapped:
            warnings.append(f"{prim.GetPath()}: blendshape target(s) {', '.join(matching.unmapped)} take no ARKit "
                            f"channel (not driven)")
    return errors, warnings



def bound_weights(mesh: Usd.Prim, times) -> tuple[tuple[str, ...], np.ndarray] | None:
    """(blendShapes, weights [N, K]) of the animation bound to ``mesh``'s skeleton at ``times``;
    None without a sound rig or a bound, time-sampled animation."""
    if rig_problems(mesh):
        return None
    anim = bound_animation(mesh.GetStage(), read_rig(mesh))
    if anim is None or not anim.GetBlendShapeWeightsAttr().GetNumTimeSamples():
        return None
    shape_names = tuple(str(n) for n in anim.GetBlendShapesAttr().Get() or [])
    attr = anim.GetBlendShapeWeightsAttr()
    weights = np.stack([np.asarray(attr.Get(float(t)), np.float32) for t in times])
    return (shape_names, weights) if weights.shape[1:] == (len(shape_names),) else None


def posed_points(mesh: Usd.Prim, times) -> np.ndarray | None:
    """``[N, V, 3]`` the mesh's rest points deformed by its bound animation's blendshape weights at
    ``times`` (what a DCC shows for a blendShapes result); None without a rig or a bound animation."""
    bound = bound_weights(mesh, times)
    if bound is None:
        return None
    shape_names, weights = bound
    rig = read_rig(mesh)
    rest = np.asarray(mesh.GetAttribute("points").Get(Usd.TimeCode.Default()), np.float32)
    keep = [k for k, n in enumerate(shape_names) if n in rig.targets]
    offsets = rig.offsets(mesh.GetStage(), len(rest))[[rig.targets.index(shape_names[k]) for k in keep]]
    flat = weights[:, keep] @ offsets.reshape(len(keep), -1)
    return rest + flat.reshape(len(times), *rest.shape)
