"""A small talking-head shot to try the renderer on (tests, benchmark, docs).

The head is the project's default head (`difface_usd.assets.default_head()`) with its
`jawOpen` blendshape animated, coloured per region (skin, lips, eyes, teeth, tongue).
Usage: `python -m hydra_preview.sample_stage OUT.usda [--frames N] [--fps F]`.
"""
from __future__ import annotations

import argparse
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import soundfile
from pxr import Sdf, Usd, UsdGeom, UsdMedia, Vt

from difface_usd.assets import default_head
from difface_usd.atomic import replacing
from difface_usd.stage.layers import atomic_export

SKIN = (0.50, 0.30, 0.22)    # linear RGB albedos
LIPS = (0.36, 0.12, 0.11)
EYES = (0.04, 0.035, 0.03)
SCLERA = (0.62, 0.60, 0.56)
TEETH = (0.60, 0.58, 0.50)
TONGUE = (0.30, 0.07, 0.07)


@dataclass
class Head:
    points: np.ndarray      # [V, 3] rest pose, metres, Y up, facing +Z
    faces: np.ndarray       # [F, 3] int32
    jaw_open: np.ndarray    # [V, 3] displacement at jawOpen = 1
    colors: np.ndarray      # [V, 3] linear RGB
    mouth_point: np.ndarray  # [3] centre of the lips region (tests look for motion there)


def sample_head() -> Head:
    """The default head with preview colours per region."""
    asset = default_head()
    points = np.asarray(asset.points, np.float32)
    colors = np.tile(np.array(SKIN, np.float32), (len(points), 1))
    regions = {k: np.asarray(v, np.int64) for k, v in asset.regions.items()}
    lips = regions.get("lips", np.zeros(0, np.int64))
    colors[lips] = LIPS
    for name, color in (("teeth_upper", TEETH), ("teeth_lower", TEETH), ("tongue", TONGUE)):
        colors[regions.get(name, [])] = color
    for name in ("eye_left", "eye_right"):   # white eyeballs with a dark cap in front (iris)
        eye = regions.get(name, np.zeros(0, np.int64))
        if len(eye):
            z = points[eye, 2]
            colors[eye] = SCLERA
            colors[eye[z > z.max() - 0.06 * (z.max() - z.min())]] = EYES
    mouth = points[lips].mean(0) if len(lips) else points.mean(0)
    return Head(points, np.asarray(asset.faces, np.int32), np.asarray(asset.blendshapes["jawOpen"], np.float32),
                colors, mouth)


def talking_weights(n_frames: int, fps: float) -> np.ndarray:
    """jawOpen per frame: syllables at ~4 Hz with varying strength, closed at both ends."""
    t = np.arange(n_frames) / fps
    w = np.clip(np.sin(2 * math.pi * 4.0 * t) * (0.7 + 0.3 * np.sin(2 * math.pi * 0.9 * t)), 0.0, 1.0)
    w[0] = w[-1] = 0.0
    return w.astype(np.float32)


def speech_like_audio(weights: np.ndarray, fps: float, sample_rate: int = 48000) -> np.ndarray:
    """A voiced buzz whose loudness follows the jaw: a stand-in for dialogue, in sync by design."""
    n = int(round(len(weights) / fps * sample_rate))
    t = np.arange(n) / sample_rate
    env = np.interp(t, np.arange(len(weights)) / fps, weights)
    voice = sum(np.sin(2 * math.pi * 140.0 * k * t) / k for k in range(1, 6))
    return (0.25 * env * voice / 2.3).astype(np.float32)


def _define_mesh(stage, path, points, faces, colors):
    mesh = UsdGeom.Mesh.Define(stage, path)
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(faces), 3, np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(faces.reshape(-1).astype(np.int32)))
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.vertex).Set(Vt.Vec3fArray.FromNumpy(colors.astype(np.float32)))
    mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points.astype(np.float32)))
    mesh.CreateExtentAttr(UsdGeom.Mesh.ComputeExtent(Vt.Vec3fArray.FromNumpy(points.astype(np.float32))))
    return mesh


def build_sample_stage(path: str | Path, *, n_frames: int = 24, fps: float = 24.0, start: int = 1,
                       jaw: np.ndarray | None = None, audio: bool = True, head: Head | None = None) -> Head:
    """Write a shot: /Head/Face (animated jawOpen) and a /Dialog SpatialAudio
    prim with a WAV beside the stage that lasts exactly the shot. Returns the head used."""
    path = Path(path)
    head = head or sample_head()
    jaw = talking_weights(n_frames, fps) if jaw is None else np.asarray(jaw, np.float32)
    stage = Usd.Stage.CreateInMemory()
    stage.SetTimeCodesPerSecond(fps)
    stage.SetFramesPerSecond(fps)
    stage.SetStartTimeCode(start)
    stage.SetEndTimeCode(start + len(jaw) - 1)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    root = UsdGeom.Xform.Define(stage, "/Head")
    stage.SetDefaultPrim(root.GetPrim())
    face = _define_mesh(stage, "/Head/Face", head.points, head.faces, head.colors)
    for i, w in enumerate(jaw):
        pts = Vt.Vec3fArray.FromNumpy(head.points + float(w) * head.jaw_open)
        face.GetPointsAttr().Set(pts, start + i)
        face.GetExtentAttr().Set(UsdGeom.Mesh.ComputeExtent(pts), start + i)
    if audio:
        wav = path.with_suffix(".wav")
        with replacing(wav) as tmp:
            soundfile.write(str(tmp), speech_like_audio(jaw, fps), 48000, subtype="PCM_16")
        dialog = UsdMedia.SpatialAudio.Define(stage, "/Dialog")
        dialog.CreateFilePathAttr(Sdf.AssetPath(f"./{wav.name}"))
        dialog.CreateAuralModeAttr(UsdMedia.Tokens.nonSpatial)
        dialog.CreatePlaybackModeAttr(UsdMedia.Tokens.onceFromStartToEnd)
        dialog.CreateStartTimeAttr(Sdf.TimeCode(start))
        dialog.CreateEndTimeAttr(Sdf.TimeCode(start + len(jaw)))  # stops playing as the last frame ends
        dialog.CreateMediaOffsetAttr(0.0)
    atomic_export(stage.GetRootLayer(), path)   # temporary file + rename; reloads a cached layer
    return head


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out")
    parser.add_argument("--frames", type=int, default=48)
    parser.add_argument("--fps", type=float, default=24.0)
    args = parser.parse_args(argv)
    head = build_sample_stage(args.out, n_frames=args.frames, fps=args.fps)
    print(f"wrote {args.out} (default head, {len(head.points)} points, {args.frames} frames)")


if __name__ == "__main__":
    main()
