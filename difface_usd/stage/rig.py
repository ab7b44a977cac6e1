"""``difface rig``: an overlay layer that makes an asset's face mesh a UsdSkel blendshape rig.

The overlay sublayers the published asset (never written) and adds, with core UsdSkel schemas:
the mesh's parent retyped ``SkelRoot``, a one-joint ``Skeleton``, one ``BlendShape`` prim per
ARKit target under the mesh (sparse offsets), and ``SkelBindingAPI`` on the mesh
(``skel:blendShapes``, ``skel:blendShapeTargets``, ``skel:skeleton``, constant joint influences,
``geomBindTransform``). Shots reference the overlay instead of the asset; a result layer then binds
its ``SkelAnimation`` to the skeleton. This is the layout Blender 4.5 imports as shape keys.

The targets come from the default head. A mesh of another topology needs a ``transfer``: a
function from default-head points ``[..., V_head, 3]`` to its own points ``[..., V, 3]``. Given
none, ``bound_transfer`` asks the character binding for the mesh's (when the build has it);
nothing else here depends on where the targets come from.
"""
from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdSkel, Vt

from difface_usd.assets import ARKIT_NAMES
from difface_usd.assets.healing import healed_head
from difface_usd.stage import names
from difface_usd.stage.binding import read_binding
from difface_usd.stage.layers import atomic_export, relative_asset_path
from difface_usd.stage.request import api_prims
from difface_usd.stage.skel import RigError, read_rig
from difface_usd.stage.stage_io import open_stage
from difface_usd.topology import same_order

Transfer = Callable[[np.ndarray], np.ndarray]
SPARSE_EPS = 1e-9          # metres: an offset below this is "not moved" (left out of pointIndices)


@dataclass(frozen=True)
class RigSummary:
    layer: str
    asset: str
    mesh: str
    skel_root: str
    skeleton: str
    targets: int

    def as_dict(self) -> dict:
        return {"layer": self.layer, "asset": self.asset, "mesh": self.mesh, "skelRoot": self.skel_root,
                "skeleton": self.skeleton, "targets": self.targets}


def arkit_targets(mesh: str, rest: np.ndarray, transfer: Transfer | None = None) -> dict[str, np.ndarray]:
    """The 52 ARKit offsets [V, 3] for a mesh with rest points ``rest``: the default head's own, or
    carried over by ``transfer`` (posed minus neutral, both through the transfer)."""
    head = healed_head()           # the engine heals the blinks; the rig's targets match it
    if transfer is not None:
        neutral = np.asarray(transfer(head.points), np.float32)
        posed = np.asarray(transfer(head.pose(np.eye(len(ARKIT_NAMES), dtype=np.float32))), np.float32)
        if neutral.shape != rest.shape or posed.shape != (len(ARKIT_NAMES), *rest.shape):
            raise RigError(f"{mesh}: the transfer gave {posed.shape[1:]} points per shape, the mesh has {rest.shape}")
        return {n: posed[i] - neutral for i, n in enumerate(ARKIT_NAMES)}
    if not same_order(head.points, rest):
        raise RigError(f"{mesh}: has {len(rest)} points, not the default head's {len(head.points)} in its vertex "
                       "order; bind the character first, or give it its own ARKit-named blendshapes")
    return dict(head.blendshapes)


def bound_transfer(mesh: Usd.Prim) -> Transfer | None:
    """The character binding's transfer for ``mesh`` when it carries a binding (``difface bind``), else None."""
    binding = read_binding(mesh)
    return binding.transfer if binding is not None else None


def _face_mesh(stage: Usd.Stage, asset: Path) -> Usd.Prim:
    faces, _, problems = api_prims(stage)
    if problems:
        raise RigError(problems[0])
    if len(faces) != 1:
        raise RigError(f"{asset}: rig needs exactly one {names.FACE_API} mesh, found {len(faces)}")
    mesh = faces[0]
    if mesh.HasAPI(UsdSkel.BindingAPI) and UsdSkel.BindingAPI(mesh).GetBlendShapesAttr().Get():
        raise RigError(f"{mesh.GetPath()}: already has UsdSkel blendshapes; a rig with ARKit names (or a "
                       f"{names.NAME_MAP}) is driven as it is")
    if mesh.GetPath().GetParentPath() == Sdf.Path.absoluteRootPath:
        raise RigError(f"{mesh.GetPath()}: the mesh needs a parent prim to become its SkelRoot")
    return mesh


def _author_skeleton(stage: Usd.Stage, root: Sdf.Path) -> UsdSkel.Skeleton:
    skel = UsdSkel.Skeleton.Define(stage, root.AppendChild(names.RIG_SKELETON))
    skel.CreateJointsAttr(Vt.TokenArray([names.RIG_JOINT]))
    skel.CreateBindTransformsAttr(Vt.Matrix4dArray([Gf.Matrix4d(1)]))
    skel.CreateRestTransformsAttr(Vt.Matrix4dArray([Gf.Matrix4d(1)]))
    return skel


def _author_targets(stage: Usd.Stage, mesh: Usd.Prim, targets: dict[str, np.ndarray]) -> list[Sdf.Path]:
    paths = []
    for name, offsets in targets.items():
        if mesh.GetChild(name):
            raise RigError(f"{mesh.GetPath().AppendChild(name)}: exists already; cannot add the {name} target there")
        shape = UsdSkel.BlendShape.Define(stage, mesh.GetPath().AppendChild(name))
        moved = np.nonzero(np.abs(offsets).max(axis=1) > SPARSE_EPS)[0].astype(np.int32)
        if not len(moved):          # empty pointIndices would read as "every point": keep one zero offset
            moved = np.zeros(1, np.int32)
        shape.CreateOffsetsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(offsets[moved], np.float32)))
        shape.CreatePointIndicesAttr(Vt.IntArray.FromNumpy(moved))
        paths.append(shape.GetPath())
    return paths


def _bind_mesh(mesh: Usd.Prim, skel: UsdSkel.Skeleton, shape_names: list[str], paths: list[Sdf.Path]) -> None:
    binding = UsdSkel.BindingAPI.Apply(mesh)
    binding.CreateBlendShapesAttr(Vt.TokenArray(shape_names))
    binding.CreateBlendShapeTargetsRel().SetTargets(paths)
    binding.CreateSkeletonRel().SetTargets([skel.GetPath()])
    binding.CreateJointIndicesPrimvar(constant=True, elementSize=1).Set(Vt.IntArray([0]))
    binding.CreateJointWeightsPrimvar(constant=True, elementSize=1).Set(Vt.FloatArray([1.0]))
    binding.CreateGeomBindTransformAttr(Gf.Matrix4d(1))


def default_rig_path(asset: str | os.PathLike) -> Path:
    asset = Path(asset).absolute()
    return asset.with_name(f"{asset.stem}.rig.usdc")


def write_rig_layer(asset: str | os.PathLike, out: str | os.PathLike | None = None, *,
                    transfer: Transfer | None = None) -> RigSummary:
    """Write the rig overlay of ``asset`` to ``out`` (default ``ASSET.rig.usdc``); ``asset`` is only read."""
    asset = Path(asset).absolute()
    out = Path(out).absolute() if out else default_rig_path(asset)
    if out == asset:
        raise RigError(f"{out}: the rig overlay cannot replace the asset it rigs")
    if out.suffix not in (".usda", ".usdc", ".usd"):
        raise RigError(f"{out}: the rig overlay must be a .usda, .usdc or .usd file")
    source = open_stage(asset)
    if not source.GetDefaultPrim():
        raise RigError(f"{asset}: has no defaultPrim, so shots cannot reference its rig")
    mesh_path = _face_mesh(source, asset).GetPath()

    layer = Sdf.Layer.CreateAnonymous(out.name)
    layer.subLayerPaths.append(str(asset))        # absolute while authoring; relative in the file
    layer.defaultPrim = source.GetDefaultPrim().GetName()
    stage = Usd.Stage.Open(layer)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.GetStageUpAxis(source))
    UsdGeom.SetStageMetersPerUnit(stage, UsdGeom.GetStageMetersPerUnit(source))
    mesh = stage.GetPrimAtPath(mesh_path)
    rest = np.asarray(UsdGeom.Mesh(mesh).GetPointsAttr().Get(Usd.TimeCode.Default()), np.float32)
    targets = arkit_targets(str(mesh_path), rest, transfer or bound_transfer(mesh))
    root = mesh_path.GetParentPath()
    stage.OverridePrim(root).SetTypeName("SkelRoot")
    skel = _author_skeleton(stage, root)
    _bind_mesh(mesh, skel, list(targets), _author_targets(stage, mesh, targets))
    read_rig(mesh)                                 # the composed rig is sound before anything is written
    del stage
    layer.subLayerPaths[0] = relative_asset_path(layer, asset, base=out.parent)
    atomic_export(layer, out)
    return RigSummary(layer=str(out), asset=str(asset), mesh=str(mesh_path), skel_root=str(root),
                      skeleton=str(skel.GetPath()), targets=len(targets))
