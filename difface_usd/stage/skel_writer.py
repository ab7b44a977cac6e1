"""Blendshape weights in a result layer: a ``SkelAnimation`` per take, bound to the rig's skeleton.

Sdf-level like the point writer. The animation lives under the result's variant host (so each take
of ``diffaceSample`` carries its own weights) and holds ``blendShapes`` (the rig's target names),
time-sampled ``blendShapeWeights`` and the skeleton's rest pose as constant joint transforms (a
SkelAnimation that animates no joint would leave DCCs such as Blender without joint data). The
skeleton's ``skel:animationSource`` is authored outside the variants: every take uses one path.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pxr import Sdf, Vt

from difface_usd.stage import names


@dataclass
class SkelResult:
    """One target's weights for its rig, one entry per take."""

    mesh: str
    skeleton: str
    animation: str                  # path of the SkelAnimation prim (under the result's host)
    shape_names: tuple[str, ...]    # rig targets the weights drive, in weight order
    joints: Vt.TokenArray
    translations: Vt.Vec3fArray     # the skeleton's rest pose, one entry per joint
    rotations: Vt.QuatfArray
    scales: Vt.Vec3hArray
    weights: np.ndarray             # [S, N, K] float32 in [0, 1]
    bind: bool                      # False for output "both": the points already deform the mesh
    provenance: dict | None = None  # output mode, solver priors, fit of the re-posed points (mm)


def _uniform(spec: Sdf.PrimSpec, name: str, type_name, value) -> None:
    Sdf.AttributeSpec(spec, name, type_name, Sdf.VariabilityUniform).default = value


def write_animation(layer: Sdf.Layer, path: Sdf.Path, skel: SkelResult, sample: int, times: np.ndarray) -> None:
    spec = Sdf.CreatePrimInLayer(layer, path)
    spec.specifier = Sdf.SpecifierDef
    spec.typeName = "SkelAnimation"
    _uniform(spec, "blendShapes", Sdf.ValueTypeNames.TokenArray, Vt.TokenArray(list(skel.shape_names)))
    _uniform(spec, "joints", Sdf.ValueTypeNames.TokenArray, skel.joints)
    Sdf.AttributeSpec(spec, "translations", Sdf.ValueTypeNames.Float3Array).default = skel.translations
    Sdf.AttributeSpec(spec, "rotations", Sdf.ValueTypeNames.QuatfArray).default = skel.rotations
    Sdf.AttributeSpec(spec, "scales", Sdf.ValueTypeNames.Half3Array).default = skel.scales
    weights = Sdf.AttributeSpec(spec, "blendShapeWeights", Sdf.ValueTypeNames.FloatArray)
    for t, frame in zip(times, skel.weights[sample]):
        layer.SetTimeSample(weights.path, float(t), Vt.FloatArray.FromNumpy(np.ascontiguousarray(frame, np.float32)))


def bind_animation(layer: Sdf.Layer, skel: SkelResult) -> None:
    """``skel:animationSource`` of the skeleton -> the animation (SkelBindingAPI applied)."""
    spec = Sdf.CreatePrimInLayer(layer, skel.skeleton)
    schemas = spec.GetInfo("apiSchemas")
    if "SkelBindingAPI" not in schemas.prependedItems:
        spec.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=list(schemas.prependedItems) + ["SkelBindingAPI"]))
    rel = Sdf.RelationshipSpec(spec, "skel:animationSource", custom=False)
    rel.targetPathList.explicitItems = [Sdf.Path(skel.animation)]


def animation_path(host: str) -> str:
    return str(Sdf.Path(host).AppendChild(names.ANIMATION))
