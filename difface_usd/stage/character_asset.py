"""Write a character (``difface_usd.characters.make``) as a USD head asset: ``/Character`` (Xform,
DiffaceHeadAPI, no pivot: the binding derives it) with ``/Character/Geo`` (Mesh, DiffaceFaceAPI)."""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from pxr import Sdf, Usd, UsdGeom, Vt

from difface_usd.characters.make import Character
from difface_usd.stage import names
from difface_usd.stage.layers import atomic_export

ROOT = "/Character"
MESH = ROOT + "/Geo"


def write_character_asset(path: str | os.PathLike, character: Character) -> Path:
    path = Path(path).absolute()
    stage = Usd.Stage.Open(Sdf.Layer.CreateAnonymous(path.name))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z if character.up_axis == "Z" else UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, character.meters_per_unit)
    root = UsdGeom.Xform.Define(stage, ROOT).GetPrim()
    stage.SetDefaultPrim(root)
    root.ApplyAPI(names.HEAD_API)
    mesh = UsdGeom.Mesh.Define(stage, MESH)
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(character.points, np.float32)))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(character.faces)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.ascontiguousarray(character.faces, np.int32).ravel()))
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateExtentAttr(UsdGeom.PointBased.ComputeExtent(mesh.GetPointsAttr().Get()))
    mesh.GetPrim().ApplyAPI(names.FACE_API)
    atomic_export(stage.GetRootLayer(), path)
    return path
