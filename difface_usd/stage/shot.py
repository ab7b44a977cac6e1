"""Author new shots: a head asset (mesh under a pivot xform, APIs applied) and a shot that
references it with a SpatialAudio prim.

The mesh lives in its own asset layer on purpose: a result layer is a sublayer of the shot, and
sublayer opinions beat referenced ones but not the root layer's own. Used by ``difface synth``
and ``demo`` (with the default head) and by tests (with tiny meshes).
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from pxr import Sdf, Usd, UsdGeom, UsdMedia, Vt

from difface_usd.errors import StageError
from difface_usd.stage import names
from difface_usd.stage.layers import atomic_export, relative_asset_path

ASSET_ROOT = "/Head"
SHOT_ROOT = "/Shot"
AUDIO_PATH = "/Shot/Audio"
HEAD_PATH = "/Shot/Head"


def head_asset_path(shot_path: str | os.PathLike) -> Path:
    """Where a new shot's own head asset goes: ``SHOT.head.usda`` beside it."""
    shot_path = Path(shot_path)
    return shot_path.with_name(f"{shot_path.stem}.head.usda")


def _new_stage(path: Path) -> Usd.Stage:
    stage = Usd.Stage.Open(Sdf.Layer.CreateAnonymous(path.name))
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, UsdGeom.LinearUnits.meters)
    return stage


def write_head_asset(path: str | os.PathLike, points: np.ndarray, faces: np.ndarray, pivot: np.ndarray) -> Path:
    """``/Head`` (Xform, DiffaceHeadAPI, pivot) with ``/Head/Face`` (Mesh, DiffaceFaceAPI); triangles."""
    path = Path(path).absolute()
    stage = _new_stage(path)
    head = UsdGeom.Xform.Define(stage, ASSET_ROOT).GetPrim()
    stage.SetDefaultPrim(head)
    head.ApplyAPI(names.HEAD_API)
    head.CreateAttribute(names.PIVOT, Sdf.ValueTypeNames.Point3f, variability=Sdf.VariabilityUniform).Set(
        tuple(float(v) for v in pivot))
    mesh = UsdGeom.Mesh.Define(stage, ASSET_ROOT + "/Face")
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(points, np.float32)))
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray([3] * len(faces)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(np.ascontiguousarray(faces, np.int32).ravel()))
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateExtentAttr(UsdGeom.PointBased.ComputeExtent(mesh.GetPointsAttr().Get()))
    mesh.GetPrim().ApplyAPI(names.FACE_API)
    atomic_export(stage.GetRootLayer(), path)
    return path


def face_in_asset(head_asset: str | os.PathLike) -> Sdf.Path:
    """Where the asset's DiffaceFaceAPI mesh lands in a shot that references it at ``/Shot/Head``."""
    return _asset_face(head_asset)[1]


def _asset_face(head_asset: str | os.PathLike) -> tuple[Usd.Stage, Sdf.Path]:
    """The asset's stage and where its DiffaceFaceAPI mesh lands under ``/Shot/Head``."""
    from difface_usd.stage.stage_io import open_stage

    asset = open_stage(head_asset)
    root = asset.GetDefaultPrim()
    if not root:
        raise StageError(f"{head_asset}: has no defaultPrim to reference")
    for prim in Usd.PrimRange(root):
        if prim.HasAPI(names.FACE_API):
            return asset, prim.GetPath().ReplacePrefix(root.GetPath(), Sdf.Path(HEAD_PATH))
    raise StageError(f"{head_asset}: no prim under {root.GetPath()} has {names.FACE_API}")


def write_shot(shot_path: str | os.PathLike, head_asset: str | os.PathLike, *, audio: str | None,
               tcps: float = 24.0, start: float = 1.0, media_offset: float = 0.0, duration: float = 1.0,
               samples: int = 1, seed: int = 0, output: str | None = None) -> Path:
    """A shot referencing ``head_asset`` at ``/Shot/Head``, with ``audio`` playing from ``start``.

    The asset's defaultPrim is referenced; its DiffaceFaceAPI mesh gets the audio and settings.

    ``duration`` (seconds) sets the stage's end time code (the processor itself follows the audio).
    ``output`` authors ``difface:output`` (points / blendShapes / both) on the mesh.
    """
    shot_path = Path(shot_path).absolute()
    asset, face_path = _asset_face(head_asset)
    stage = _new_stage(shot_path)
    # A reference does not convert units or up axis: the shot takes the asset's, so a Z-up or
    # centimetre character stands upright at its own size in the shot (and in its preview).
    UsdGeom.SetStageUpAxis(stage, UsdGeom.GetStageUpAxis(asset))
    UsdGeom.SetStageMetersPerUnit(stage, UsdGeom.GetStageMetersPerUnit(asset))
    stage.SetTimeCodesPerSecond(tcps)
    stage.SetFramesPerSecond(tcps)
    stage.SetStartTimeCode(start)
    stage.SetEndTimeCode(start + max(1, int(round(duration * tcps))) - 1)
    stage.SetDefaultPrim(UsdGeom.Xform.Define(stage, SHOT_ROOT).GetPrim())
    face = stage.OverridePrim(face_path)
    stage.GetPrimAtPath(HEAD_PATH).SetSpecifier(Sdf.SpecifierDef)
    face.CreateAttribute(names.SAMPLES, Sdf.ValueTypeNames.Int, variability=Sdf.VariabilityUniform).Set(samples)
    face.CreateAttribute(names.SEED, Sdf.ValueTypeNames.Int, variability=Sdf.VariabilityUniform).Set(seed)
    if output is not None:
        face.CreateAttribute(names.OUTPUT, Sdf.ValueTypeNames.Token, variability=Sdf.VariabilityUniform).Set(output)
    if audio is not None:
        clip = UsdMedia.SpatialAudio.Define(stage, AUDIO_PATH)
        clip.CreateFilePathAttr(Sdf.AssetPath(relative_asset_path(stage.GetRootLayer(), audio, base=shot_path.parent)))
        clip.CreateAuralModeAttr(UsdMedia.Tokens.nonSpatial)
        clip.CreateStartTimeAttr(Sdf.TimeCode(start))
        clip.CreateMediaOffsetAttr(float(media_offset))
        face.CreateRelationship(names.AUDIO_REL).SetTargets([Sdf.Path(AUDIO_PATH)])
    layer = stage.GetRootLayer()
    del stage            # add the reference without composing it from an anonymous layer (bogus warning)
    layer.GetPrimAtPath(HEAD_PATH).referenceList.Prepend(
        Sdf.Reference(relative_asset_path(layer, head_asset, base=shot_path.parent)))
    atomic_export(layer, shot_path)
    return shot_path
