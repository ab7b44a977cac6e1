"""Read a take for personalisation: a tracked or animated face mesh (time-sampled points), its
recorded line (the mesh's ``difface:audio`` target, else the take's only SpatialAudio prim) and,
where the take has one, the head's tracked rotation (``head_motion``).

Every check runs here, where the take enters, so ``difface personalize`` writes nothing for a bad
take. The mesh must have the model's topology, or carry a character binding to it (#9: read
through ``difface_usd.stage.binding.read_binding`` when that module is in the build; ``_to_model``).
"""
from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdMedia

from difface_usd.errors import AudioError, StageError, TopologyError
from difface_usd.stage import names
from difface_usd.stage.audio import ShotAudio, read_shot_audio, spatial_audio
from difface_usd.stage.rotation import (axis_angle_to_quat, in_axes, matrix_to_axis_angle, model_to_head_axes,
                                        nearest_rotation, quat_to_axis_angle)
from difface_usd.stage.stage_io import open_stage
from difface_usd.stage.timing import resample_frames, resample_rotations
from difface_usd.topology import MAX_STRETCH, neighbour_stretch

MIN_TAKE_S = 3.0


@dataclass
class Take:
    """One take on the model's frame grid."""

    file: str
    prim: str
    fps: float                  # the model's frame rate the vertices are resampled to
    vertices: np.ndarray        # [F, V, 3] float32, metres, the mesh's local space
    rest: np.ndarray            # [V, 3] the mesh's untimed points (else its first frame)
    audio: ShotAudio
    head: np.ndarray | None = None   # [F, 3] axis-angle radians in the model's axes; None: no head motion
    head_prim: str | None = None

    @property
    def seconds(self) -> float:
        return self.vertices.shape[0] / self.fps


def _mesh(stage: Usd.Stage, prim: str | None, file: str) -> Usd.Prim:
    if prim is not None:
        found = stage.GetPrimAtPath(prim)
        if not found or not found.IsA(UsdGeom.Mesh):
            raise StageError(f"{file}:{prim}: no Mesh prim there")
        return found
    animated = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)
                and UsdGeom.Mesh(p).GetPointsAttr().GetNumTimeSamples() > 0]
    if len(animated) != 1:
        listed = ", ".join(str(p.GetPath()) for p in animated) or "none"
        raise StageError(f"{file}: {len(animated)} meshes with time-sampled points ({listed}); choose one with --prim")
    return animated[0]


def _audio(stage: Usd.Stage, mesh: Usd.Prim, file: str) -> ShotAudio:
    rel = mesh.GetRelationship(names.AUDIO_REL)
    targets = rel.GetForwardedTargets() if rel else []
    if targets:
        return read_shot_audio(spatial_audio(stage, targets[0], str(mesh.GetPath())))
    prims = [p for p in stage.Traverse() if p.IsA(UsdMedia.SpatialAudio)]
    if len(prims) != 1:
        raise AudioError(f"{file}: {len(prims)} SpatialAudio prims and no {names.AUDIO_REL} on {mesh.GetPath()}; "
                         f"point {names.AUDIO_REL} at the take's line")
    return read_shot_audio(UsdMedia.SpatialAudio(prims[0]))


def _bound(mesh: Usd.Prim):
    """The mesh's character binding (#9) once that module is in the build, else None."""
    try:
        from difface_usd.stage.binding import read_binding
    except ImportError:
        return None
    return read_binding(mesh)


def _head_prim(mesh: Usd.Prim) -> Usd.Prim | None:
    """The prim whose rotation is the take's head motion: the mesh's nearest ancestor (or itself)
    with DiffaceHeadAPI, else the nearest whose transform is animated; None if neither moves."""
    chain = [p for p in _ancestry(mesh) if p.IsA(UsdGeom.Xformable)]
    moving = [p for p in chain if UsdGeom.Xformable(p).TransformMightBeTimeVarying()]
    marked = [p for p in chain if p.HasAPI(names.HEAD_API)]
    if marked:
        return marked[0] if marked[0] in moving else None
    return moving[0] if moving else None


def _ancestry(prim: Usd.Prim):
    while prim and not prim.IsPseudoRoot():
        yield prim
        prim = prim.GetParent()


def head_motion(mesh: Usd.Prim, times, *, to_model_axes: np.ndarray, where: str) -> tuple[np.ndarray, str] | None:
    """([N, 3] axis-angle per time code in the model's axes, the head prim) or None: the rotation of
    the head prim's own transform (``_head_prim``; its parents place the character and are not
    motion). ``to_model_axes`` [3, 3] turns the mesh's axes into the model's (identity for the
    model's own topology, the binding's rotation for a bound character)."""
    head = _head_prim(mesh)
    if head is None:
        return None
    xformable = UsdGeom.Xformable(head)
    cache = UsdGeom.XformCache(Usd.TimeCode.Default())
    mesh_in_head, _ = cache.ComputeRelativeTransform(mesh, head)
    head_to_model = model_to_head_axes(np.asarray(mesh_in_head)[:3, :3], to_model_axes).T
    _check_finite_ops(xformable, times, f"{where}: the head {head.GetPath()}")
    local = np.stack([np.asarray(xformable.GetLocalTransformation(Usd.TimeCode(t)))[:3, :3].T for t in times])
    turns = np.stack([nearest_rotation(m) for m in local])
    if (np.linalg.det(turns) < 0).any():
        raise StageError(f"{where}: the head {head.GetPath()} mirrors (negative scale); mirror a parent prim instead")
    rotations = matrix_to_axis_angle(turns)
    return in_axes(rotations, head_to_model), str(head.GetPath())


def _check_finite_ops(xformable: UsdGeom.Xformable, times, what: str) -> None:
    """Every xform op value at every time finite: Gf turns a NaN quaternion into no rotation
    without a word, so the composed transform cannot show it."""
    for op in xformable.GetOrderedXformOps():
        for t in times:
            value = op.Get(Usd.TimeCode(t))
            parts = [value.GetReal(), *value.GetImaginary()] if hasattr(value, "GetReal") else value
            if value is not None and not np.isfinite(np.asarray(parts, np.float64)).all():
                raise StageError(f"{what}: {op.GetOpName()} at time {t:g} holds NaN or infinite values")


def _to_model(mesh: Usd.Prim, points: np.ndarray, template: np.ndarray, where: str):
    """(a map from the take's points to the model's vertices, [3, 3] the mesh's axes in the
    model's): identity for the model's own topology, the character binding's ``to_template`` and
    rotation for a bound mesh."""
    n = template.shape[0]
    if points.shape[1] != n:
        binding = _bound(mesh)
        if binding is None:
            raise TopologyError(f"{where}: mesh has {points.shape[1]} points; the face model has {n} and the mesh "
                                "has no character binding to it")
        return (lambda p: np.asarray(binding.to_template(p), np.float32)), binding.similarity.rotation
    stretch = neighbour_stretch(template, points[0])
    if stretch > MAX_STRETCH:
        raise TopologyError(f"{where}: mesh has the model's {n} points but not its vertex order "
                            f"(neighbours {stretch:.0f}x farther apart)")
    return (lambda p: p), np.eye(3)


def read_take(path: str | os.PathLike, *, template: np.ndarray, fps: float, prim: str | None = None) -> Take:
    """The take in ``path``, checked: animated points (finite), model topology, audio in sync, long enough."""
    file = os.path.abspath(os.fspath(path))
    stage = open_stage(file)
    mesh = _mesh(stage, prim, file)
    where = f"{file}:{mesh.GetPath()}"
    attr = UsdGeom.Mesh(mesh).GetPointsAttr()
    times = attr.GetTimeSamples()
    if len(times) < 2:
        raise StageError(f"{where}: points have {len(times)} time samples; a take needs animated points")
    tcps = stage.GetTimeCodesPerSecond()
    grid = np.arange(times[0], times[-1] + 0.5)
    if len(grid) != len(times) or not np.allclose(grid, times):
        raise StageError(f"{where}: points are not sampled on every frame from {times[0]:g} to {times[-1]:g}")
    points = np.stack([np.asarray(attr.Get(t), dtype=np.float32) for t in times])
    if not np.all(np.isfinite(points)):
        bad = int(np.argwhere(~np.isfinite(points).all(axis=(1, 2)))[0, 0])
        raise StageError(f"{where}: points at time {times[bad]:g} hold NaN or infinite values")
    to_model, axes = _to_model(mesh, points, template, where)
    seconds = len(times) / tcps
    if seconds < MIN_TAKE_S:
        raise StageError(f"{where}: the take is {seconds:.2f} s long; personalising needs at least {MIN_TAKE_S:g} s")
    audio = _audio(stage, mesh, file)
    # The animation starts at its first sample; the audio must play from there to its last frame.
    lead = (times[0] - audio.start) / tcps
    if lead < -1.0 / tcps:
        raise AudioError(f"{audio.file}: starts at frame {audio.start:g}, after the animation ({times[0]:g}) of {where}")
    if audio.duration - max(lead, 0.0) < seconds - 1.0 / tcps:
        raise AudioError(f"{audio.file}: {audio.duration - max(lead, 0.0):.3f} s of audio for {seconds:.3f} s of "
                         f"animation on {where} (more than a frame short)")
    if lead > 0:
        first = int(round(lead * audio.sample_rate))
        audio = dataclasses.replace(audio, samples=audio.samples[first:], start=float(times[0]),
                                    media_offset=audio.media_offset + lead)
    n_model = int(round(seconds * fps))
    vertices = resample_frames(np.stack([to_model(p) for p in points]), tcps, fps, n_model).astype(np.float32)
    rest_value = attr.Get(Usd.TimeCode.Default())
    rest = np.asarray(rest_value, np.float32) if rest_value is not None and len(rest_value) == points.shape[1] \
        else points[0]
    motion = head_motion(mesh, times, to_model_axes=axes, where=where)
    head = None if motion is None else \
        quat_to_axis_angle(resample_rotations(axis_angle_to_quat(motion[0]), tcps, fps, n_model)).astype(np.float32)
    return Take(file=file, prim=str(mesh.GetPath()), fps=fps, vertices=vertices, rest=to_model(rest), audio=audio,
                head=head, head_prim=None if motion is None else motion[1])


def write_take(path: str | os.PathLike, *, vertices: np.ndarray, faces: np.ndarray, tcps: float, audio: str,
               start: float = 1.0, rest: np.ndarray | None = None, head: np.ndarray | None = None) -> None:
    """A take file as a studio exports one: ``/Take/Face`` with time-sampled points on frames
    ``start``.., ``/Take/Audio`` a SpatialAudio of ``audio`` (for tests, scripts and tutorials);
    with ``head`` ([F, 3] axis-angle per frame), ``/Take`` an Xform turning the face with it."""
    from difface_usd.stage.layers import atomic_export, relative_asset_path

    layer = Sdf.Layer.CreateAnonymous(".usda")
    stage = Usd.Stage.Open(layer)
    stage.SetTimeCodesPerSecond(tcps)
    stage.SetFramesPerSecond(tcps)
    stage.SetStartTimeCode(start)
    stage.SetEndTimeCode(start + len(vertices) - 1)
    if head is not None:
        orient = UsdGeom.Xform.Define(stage, "/Take").AddOrientOp()
        for i, q in enumerate(axis_angle_to_quat(head)):
            orient.Set(Gf.Quatf(float(q[0]), Gf.Vec3f(*map(float, q[1:]))), start + i)
    mesh = UsdGeom.Mesh.Define(stage, "/Take/Face")
    mesh.GetFaceVertexCountsAttr().Set(np.full(len(faces), 3, np.int32))
    mesh.GetFaceVertexIndicesAttr().Set(np.asarray(faces, np.int32).ravel())
    if rest is not None:
        mesh.GetPointsAttr().Set(np.asarray(rest, np.float32))
    for i, frame in enumerate(vertices):
        mesh.GetPointsAttr().Set(np.asarray(frame, np.float32), start + i)
    sound = UsdMedia.SpatialAudio.Define(stage, "/Take/Audio")
    sound.GetFilePathAttr().Set(relative_asset_path(layer, audio, base=os.path.dirname(os.path.abspath(path))))
    sound.GetStartTimeAttr().Set(start)
    atomic_export(layer, path)
