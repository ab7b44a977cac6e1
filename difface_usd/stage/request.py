"""Read what to synthesize from a composed stage: targets, their settings, rest pose and time range.

A *target* is one synthesis: a DiffaceFaceAPI mesh, optionally with the DiffaceHeadAPI prim
above it (sampled together, with the mesh's settings), or a DiffaceHeadAPI prim on its own.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from pxr import Sdf, Usd, UsdGeom

from difface_usd.errors import ModelError, StageError, TopologyError
from difface_usd.limits import LIMITS, check_finite, check_number
from difface_usd.stage import LATE_REGISTRATION, names, schemas_registered
from difface_usd.stage.audio import ShotAudio, anchored_asset_path, read_shot_audio, spatial_audio
from difface_usd.stage.timing import ShotTiming, shot_for_duration
from difface_usd.stage.tokens import check_token


@dataclass(frozen=True)
class Settings:
    """Sampling settings of a target; ``None`` means the model's own default."""

    model: str | None = None
    guidance: float | None = None
    seed: int = 0
    samples: int = 1
    steps: int | None = None
    sampler: str | None = None
    conditioning: str = "audio"
    style: str = ""
    output_layer: str | None = None      # absolute path, anchored to the authoring layer
    model_name: str = ""                 # the model as authored (asset path) or an override's file name

    def overridden(self, **overrides) -> "Settings":
        settings = replace(self, **{k: v for k, v in overrides.items() if v is not None})
        return replace(settings, sampler=None) if settings.sampler == "default" else settings


@dataclass
class FaceInput:
    path: str
    rest: np.ndarray              # [V, 3] float32, the untimed points
    face_counts: np.ndarray       # faceVertexCounts
    face_indices: np.ndarray      # faceVertexIndices


@dataclass
class HeadInput:
    path: str
    pivot: np.ndarray             # [3] float32, local space
    own_ops: list[str]            # the prim's xformOpOrder without the ops difface appends


@dataclass
class Target:
    driver: str                   # the prim whose settings drive the synthesis
    settings: Settings
    shot: ShotTiming
    face: FaceInput | None = None
    head: HeadInput | None = None
    audio: ShotAudio | None = None

    @property
    def prims(self) -> list[str]:
        return [p.path for p in (self.face, self.head) if p is not None]

    @property
    def parts(self) -> tuple[str, ...]:
        return tuple(part for part, p in (("face", self.face), ("head", self.head)) if p is not None)


def _asset(prim: Usd.Prim, name: str) -> str | None:
    attr = prim.GetAttribute(name)
    if not attr or not attr.HasAuthoredValue() or not attr.Get().path:
        return None
    return anchored_asset_path(attr)


def read_settings(prim: Usd.Prim, model_override: str | None = None) -> Settings:
    def get(name):                              # fallbacks come from the schema
        return prim.GetAttribute(name).Get()

    def number(name, key):
        return check_number(get(name), LIMITS[key], f"{prim.GetPath()}.{name}")

    def token(name):
        return check_token(str(get(name)), schema=names.SAMPLING_API, prop=name, where=f"{prim.GetPath()}.{name}")

    guidance, steps, sampler = get(names.GUIDANCE), number(names.STEPS, "steps"), token(names.SAMPLER)
    model, authored_model = model_override, _asset(prim, names.MODEL)
    if model is None and authored_model:
        model = prim.GetAttribute(names.MODEL).Get().resolvedPath
        if not model:
            raise ModelError(f"{authored_model}: model not found (difface:model of {prim.GetPath()})")
    if not (isinstance(guidance, float) and math.isfinite(guidance) and guidance < 0):   # negative: model default
        guidance = number(names.GUIDANCE, "guidance")
    return Settings(
        model=model,
        model_name=prim.GetAttribute(names.MODEL).Get().path if authored_model else "",
        guidance=None if guidance is None or guidance < 0 else float(guidance),
        seed=number(names.SEED, "seed"),
        samples=number(names.SAMPLES, "samples"),
        steps=steps or None,
        sampler=None if sampler == "default" else sampler,
        conditioning=token(names.CONDITIONING),
        style=str(get(names.STYLE) or ""),
        output_layer=_asset(prim, names.OUTPUT_LAYER),
    )


def read_face(prim: Usd.Prim) -> FaceInput:
    mesh = UsdGeom.Mesh(prim)
    rest = mesh.GetPointsAttr().Get(Usd.TimeCode.Default())
    if rest is None or len(rest) == 0:
        raise TopologyError(f"{prim.GetPath()}: mesh has no rest pose (untimed points)")
    check_finite(rest, f"{prim.GetPath()}.points", "the rest pose (untimed points)", TopologyError)
    counts = mesh.GetFaceVertexCountsAttr().Get()
    indices = mesh.GetFaceVertexIndicesAttr().Get()
    return FaceInput(str(prim.GetPath()), np.asarray(rest, dtype=np.float32),
                     np.asarray(counts if counts is not None else [], dtype=np.int32),
                     np.asarray(indices if indices is not None else [], dtype=np.int32))


def read_head(prim: Usd.Prim) -> HeadInput:
    order = UsdGeom.Xformable(prim).GetXformOpOrderAttr().Get() or []
    pivot = check_finite(prim.GetAttribute(names.PIVOT).Get(), f"{prim.GetPath()}.{names.PIVOT}", "the pivot")
    return HeadInput(str(prim.GetPath()), np.asarray(pivot, dtype=np.float32),
                     [str(op) for op in order if str(op) not in names.RESULT_OPS])


def _wrong_type(prim: Usd.Prim, api: str, needs: str) -> str:
    return f"{prim.GetPath()}: {api} is applied to a {prim.GetTypeName() or 'typeless prim'}; it needs {needs}"


def api_prims(stage: Usd.Stage) -> tuple[list[Usd.Prim], list[Usd.Prim], list[str]]:
    """(face meshes, head xformables, problems): prims with our APIs, wrong prim types reported."""
    faces, heads, problems = [], [], []
    for prim in stage.Traverse():
        if prim.HasAPI(names.FACE_API):
            if prim.IsA(UsdGeom.Mesh):
                faces.append(prim)
            else:
                problems.append(_wrong_type(prim, names.FACE_API, "a Mesh"))
        if prim.HasAPI(names.HEAD_API):
            if prim.IsA(UsdGeom.Xformable):
                heads.append(prim)
            else:
                problems.append(_wrong_type(prim, names.HEAD_API, "an Xformable"))
    return faces, heads, problems


def _paired_head(face: Usd.Prim, heads: list[Usd.Prim]) -> Usd.Prim | None:
    head_paths = {h.GetPath(): h for h in heads}
    parent = face.GetPath().GetParentPath()
    while parent != Sdf.Path.absoluteRootPath and not parent.isEmpty:
        if parent in head_paths:
            return head_paths[parent]
        parent = parent.GetParentPath()
    return None


def target_prims(faces: list[Usd.Prim], heads: list[Usd.Prim]) -> list[tuple[Usd.Prim | None, Usd.Prim | None]]:
    """(face, head) per target: each face with the head above it, then the heads left alone."""
    pairs = [(f, _paired_head(f, heads)) for f in faces]
    paired: dict = {}
    for face, head in pairs:
        if head is not None:
            paired.setdefault(head.GetPath(), []).append(str(face.GetPath()))
    for head_path, meshes in paired.items():
        if len(meshes) > 1:   # one head rotation per head: two syntheses would fight over it
            raise StageError(f"{head_path}: {len(meshes)} {names.FACE_API} meshes below one {names.HEAD_API} "
                             f"({', '.join(meshes)}); apply {names.FACE_API} to one mesh per head")
    return pairs + [(None, h) for h in heads if h.GetPath() not in paired]


def _shot(stage: Usd.Stage, audio: ShotAudio | None, driver: Usd.Prim) -> ShotTiming:
    where = stage.GetRootLayer().identifier
    tcps = check_number(stage.GetTimeCodesPerSecond(), LIMITS["timeCodesPerSecond"], f"{where}: timeCodesPerSecond")
    if audio is not None:
        shot = shot_for_duration(audio.start, audio.duration, tcps)
        check_number(shot.n_frames, LIMITS["frames"], f"{audio.prim}: the audio ({audio.duration:.3f} s at {tcps:g} "
                                                       "timeCodesPerSecond)")
        return shot
    if not stage.HasAuthoredTimeCodeRange():
        raise StageError(f"{where}: {driver.GetPath()} has no audio, and the stage "
                         "has no startTimeCode/endTimeCode to sample over")
    start, end = stage.GetStartTimeCode(), stage.GetEndTimeCode()
    check_finite([start, end], where, "startTimeCode/endTimeCode")
    if end < start:
        raise StageError(f"{where}: endTimeCode {end:g} lies before startTimeCode {start:g}")
    shot = ShotTiming(float(start), int(round(end - start)) + 1, tcps)
    check_number(shot.n_frames, LIMITS["frames"], f"{where}: startTimeCode-endTimeCode")
    return shot


def read_target(stage: Usd.Stage, driver: Usd.Prim, face: Usd.Prim | None, head: Usd.Prim | None,
                **overrides) -> Target:
    settings = read_settings(driver, overrides.get("model")).overridden(**overrides)
    audio = None
    targets = driver.GetRelationship(names.AUDIO_REL).GetForwardedTargets()
    if settings.conditioning == "audio" and targets:
        audio = read_shot_audio(spatial_audio(stage, targets[0], str(driver.GetPath())))
    return Target(
        driver=str(driver.GetPath()), settings=settings, shot=_shot(stage, audio, driver),
        face=read_face(face) if face is not None else None,
        head=read_head(head) if head is not None else None, audio=audio)


def find_targets(stage: Usd.Stage, only: list[str] | None = None, **overrides) -> list[Target]:
    """Every target on ``stage`` (or those containing a prim of ``only``), settings overridden."""
    faces, heads, problems = api_prims(stage)
    if problems:
        raise StageError(problems[0])
    if not faces and not heads and not schemas_registered():
        raise StageError(f"{stage.GetRootLayer().identifier}: {LATE_REGISTRATION}")
    pairs = target_prims(faces, heads)
    if only:
        wanted = set()
        for path in only:
            prim = stage.GetPrimAtPath(path)
            if not prim:
                raise StageError(f"{path}: no such prim on {stage.GetRootLayer().identifier}")
            if not (prim.HasAPI(names.FACE_API) or prim.HasAPI(names.HEAD_API)):
                raise StageError(f"{path}: has neither {names.FACE_API} nor {names.HEAD_API}")
            wanted.add(prim.GetPath())
        pairs = [(f, h) for f, h in pairs if {p.GetPath() for p in (f, h) if p is not None} & wanted]
    if not pairs:
        raise StageError(f"{stage.GetRootLayer().identifier}: no prim has {names.FACE_API} or {names.HEAD_API}")
    return [read_target(stage, f if f is not None else h, f, h, **overrides) for f, h in pairs]
