"""Author an edit on a shot (``difface edit add``): a ``DiffaceEditAPI:<name>`` in its own edit
layer, placed in the layer stack directly above the result it edits.

Everything goes through Sdf/Usd and ``atomic_export``. The only layers written are the new edit
layer and the layer whose ``subLayerPaths`` gains it (the shot's root layer, or the layer a result
was attached to). Published layers are never touched. ``edit_manage`` lists, disables, enables
and removes edits.
"""
from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom

from difface_usd import __version__
from difface_usd.errors import EditError, OutputError, StageError
from difface_usd.stage import names
from difface_usd.stage.edits import edit_names, read_edit
from difface_usd.stage.edit_stack import StackEntry, insert_sublayer, layer_tree, results_for, writable
from difface_usd.stage.layers import atomic_export
from difface_usd.stage.request import Target, find_targets
from difface_usd.stage.stage_io import open_stage
from difface_usd.stage.timing import ShotTiming
from difface_usd.stage.tokens import allowed_tokens

EDIT_MARK = "diffaceEdit"           # customLayerData key of an edit layer written here


PARTS = allowed_tokens(names.EDIT_API, "part")      # face | head | both, from the schema registry


# ---------------------------------------------------------------------------------------------
# What to author


@dataclass(frozen=True)
class KeySource:
    """A keyframe at stage ``frame`` and where its pose comes from: the composed pose at
    ``from_frame`` (default: ``frame`` itself) or a mesh in another USD file (a sculpt)."""

    frame: float
    from_frame: float | None = None
    file: str | None = None
    prim: str | None = None           # the mesh in ``file`` (default: the one with the right point count)
    time: float | None = None         # the time to read it at (default: its only pose)


_FILE_SOURCE = re.compile(r"^(?P<file>.+?\.usd[acz]?)(?::(?P<prim>/[^@]*))?(?:@(?P<time>[-+0-9.eE]+))?$")


def _number(text: str, what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise EditError(f"{what}: {text!r} is not a number") from None
    if not np.isfinite(value):
        raise EditError(f"{what}: {text!r} is not a finite number")
    return value


def parse_key(text: str) -> KeySource:
    """``FRAME``, ``FRAME=OTHER_FRAME`` or ``FRAME=FILE.usd[:/Prim/Path][@TIME]``."""
    frame_text, _, source = text.partition("=")
    frame = _number(frame_text.strip(), f"--key {text}")
    if not source:
        return KeySource(frame)
    match = _FILE_SOURCE.match(source.strip())
    if match:
        time = match["time"]
        return KeySource(frame, file=os.path.abspath(match["file"]), prim=match["prim"] or None,
                         time=None if time is None else _number(time, f"--key {text}"))
    return KeySource(frame, from_frame=_number(source.strip(), f"--key {text} (source: a frame or a .usd file)"))


def parse_range(text: str) -> tuple[float, float]:
    """``FIRST:LAST`` (stage frames, inclusive)."""
    first, sep, last = text.partition(":")
    if not sep:
        raise EditError(f"--range {text}: expected FIRST:LAST")
    a, b = _number(first, f"--range {text}"), _number(last, f"--range {text}")
    if b < a:
        raise EditError(f"--range {text}: ends before it starts")
    return a, b


@dataclass
class EditRequest:
    name: str
    part: str = "both"
    ranges: list[tuple[float, float]] = field(default_factory=list)
    keys: list[KeySource] = field(default_factory=list)
    prim: str | None = None           # a target's face mesh or head prim (default: the only target)
    layer: str | None = None          # the edit layer to create (default: STAGE.edit.NAME.usda)


@dataclass
class AddedEdit:
    name: str
    layer: str                        # the edit layer written
    inserted_into: str                # the layer whose subLayers gained it
    prims: list[str]
    ranges: list[tuple[float, float]]
    face_keys: list[float]
    head_keys: list[float]

    def as_dict(self) -> dict:
        return {"name": self.name, "layer": self.layer, "insertedInto": self.inserted_into, "prims": self.prims,
                "ranges": [list(r) for r in self.ranges], "faceKeys": self.face_keys, "headKeys": self.head_keys}


# ---------------------------------------------------------------------------------------------
# add


def _target(stage: Usd.Stage, prim: str | None) -> Target:
    targets = find_targets(stage)
    if prim is None:
        if len(targets) != 1:
            raise StageError(f"{stage.GetRootLayer().realPath}: has {len(targets)} difface targets "
                             f"({', '.join(t.driver for t in targets)}); choose one with --prim")
        return targets[0]
    for target in targets:
        if prim in target.prims:
            return target
    raise StageError(f"{prim}: not a difface face mesh or head prim of {stage.GetRootLayer().realPath}")


def _shot_frame(shot: ShotTiming, frame: float, what: str) -> float:
    if shot.frame_of(frame) is None:
        raise EditError(f"{what}: frame {frame:g} is outside the shot (frames {shot.start:g}-{shot.end:g}) "
                        "or between its frames")
    return float(frame)


def _sculpted_points(source: KeySource, n_vertices: int) -> np.ndarray:
    """The pose of a mesh in another USD file (``--key F=pose.usda[:/Mesh][@T]``)."""
    what = f"--key {source.frame:g}={source.file}"
    stage = open_stage(source.file)
    if source.prim:
        mesh = stage.GetPrimAtPath(source.prim)
        if not mesh or not mesh.IsA(UsdGeom.Mesh):
            raise EditError(f"{source.file}:{source.prim}: no Mesh prim there")
        meshes = [mesh]
    else:
        meshes = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)
                  and len(UsdGeom.Mesh(p).GetPointsAttr().Get(Usd.TimeCode.EarliestTime()) or []) == n_vertices]
        if len(meshes) != 1:
            found = ", ".join(str(p.GetPath()) for p in meshes) or "none"
            raise EditError(f"{source.file}: {len(meshes)} meshes with {n_vertices} points ({found}); "
                            f"name one with {what}:/Path/To/Mesh")
    attr = UsdGeom.Mesh(meshes[0]).GetPointsAttr()
    samples = attr.GetTimeSamples()
    if source.time is None and len(samples) > 1:
        raise EditError(f"{source.file}:{meshes[0].GetPath()}: points have {len(samples)} time samples; "
                        f"say which pose with {what}:{meshes[0].GetPath()}@TIME")
    time = Usd.TimeCode(source.time) if source.time is not None else Usd.TimeCode.EarliestTime()
    points = attr.Get(time)
    where = f"{source.file}:{meshes[0].GetPath()}"
    if points is None:
        raise EditError(f"{where}: has no points")
    points = np.asarray(points, dtype=np.float32)
    if points.shape != (n_vertices, 3):
        raise EditError(f"{where}: has {len(points)} points, the shot's mesh has {n_vertices}")
    if not np.all(np.isfinite(points)):
        raise EditError(f"{where}: points hold NaN or infinite values")
    return points


def _composed_points(stage: Usd.Stage, path: str, frame: float) -> np.ndarray:
    points = np.asarray(UsdGeom.Mesh(stage.GetPrimAtPath(path)).GetPointsAttr().Get(frame), dtype=np.float32)
    if not np.all(np.isfinite(points)):
        raise EditError(f"{path}: composed points at frame {frame:g} hold NaN or infinite values")
    return points


def _composed_orient(stage: Usd.Stage, path: str, frame: float) -> Gf.Quatf:
    attr = stage.GetPrimAtPath(path).GetAttribute(names.ORIENT_OP)
    value = attr.Get(frame) if attr else None
    return Gf.Quatf(value) if value is not None else Gf.Quatf(1.0)


@dataclass
class _Keys:
    face: dict[float, np.ndarray] = field(default_factory=dict)
    head: dict[float, Gf.Quatf] = field(default_factory=dict)


def _resolve_keys(stage: Usd.Stage, target: Target, request: EditRequest) -> _Keys:
    keys = _Keys()
    shot = target.shot
    for source in request.keys:
        frame = _shot_frame(shot, source.frame, f"--key {source.frame:g}")
        read_at = frame if source.from_frame is None else _shot_frame(
            shot, source.from_frame, f"--key {source.frame:g}={source.from_frame:g}")
        if request.part in ("face", "both") and target.face is not None:
            keys.face[frame] = (_sculpted_points(source, len(target.face.rest)) if source.file
                                else _composed_points(stage, target.face.path, read_at))
        if request.part in ("head", "both") and target.head is not None:
            # A sculpt carries a face pose only: the head keeps its composed rotation at the key frame.
            keys.head[frame] = _composed_orient(stage, target.head.path, read_at)
    return keys


def _check_request(stage: Usd.Stage, target: Target, request: EditRequest) -> None:
    if not Sdf.Path.IsValidIdentifier(request.name) or "__" in request.name:
        raise EditError(f"--name {request.name!r}: an edit name must be a plain identifier (letters, digits, _)")
    if request.part not in PARTS:
        raise EditError(f"--part {request.part!r}: expected one of {', '.join(PARTS)}")
    if request.part == "face" and target.face is None or request.part == "head" and target.head is None:
        raise EditError(f"{target.driver}: has no {request.part} to edit")
    shot = target.shot
    for first, last in request.ranges:
        if not (np.isfinite(first) and np.isfinite(last)) or last < first:
            raise EditError(f"--range {first:g}:{last:g}: expected finite frames, FIRST <= LAST")
        if last < shot.start or first > shot.end:
            raise EditError(f"--range {first:g}:{last:g}: outside the shot (frames {shot.start:g}-{shot.end:g})")
    for path in target.prims:
        if request.name in edit_names(stage.GetPrimAtPath(path)):
            raise EditError(f"{path}: already has an edit named {request.name!r} (difface edit list)")


def _edit_prims(target: Target, request: EditRequest, keys: _Keys) -> list[str]:
    """Where the edit's API goes: the face mesh for face keys and face ranges, the head prim for
    head keys and head-only edits."""
    prims = []
    if target.face is not None and (request.part in ("face", "both")):
        prims.append(target.face.path)
    if target.head is not None and (request.part == "head" or keys.head or target.face is None):
        prims.append(target.head.path)
    return prims


def _write_edit_spec(layer: Sdf.Layer, path: str, request: EditRequest, face: dict, head: dict) -> None:
    spec = Sdf.CreatePrimInLayer(layer, path)
    spec.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=[f"{names.EDIT_API}:{request.name}"]))
    attr = lambda prop, tp: Sdf.AttributeSpec(spec, names.edit_attr(request.name, prop), tp,  # noqa: E731
                                              Sdf.VariabilityUniform if prop in ("part", "ranges") else
                                              Sdf.VariabilityVarying)
    attr("part", Sdf.ValueTypeNames.Token).default = request.part
    attr("ranges", Sdf.ValueTypeNames.Float2Array).default = [Gf.Vec2f(a, b) for a, b in request.ranges]
    if face:
        points = attr("points", Sdf.ValueTypeNames.Point3fArray)
        for frame, value in sorted(face.items()):
            layer.SetTimeSample(points.path, frame, value)
    if head:
        orient = attr("orient", Sdf.ValueTypeNames.Quatf)
        for frame, value in sorted(head.items()):
            layer.SetTimeSample(orient.path, frame, value)


def _insertion_point(entries: list[StackEntry], target: Target) -> tuple[Sdf.Layer, int]:
    """Directly above the strongest result holding this target; the top of the root's subLayers
    when there is none."""
    results = results_for(entries, target.driver)
    if not results:
        return entries[0].layer, 0
    return results[0].parent, results[0].index


def default_edit_layer(stage: Usd.Stage, name: str) -> str:
    root = Path(stage.GetRootLayer().realPath)
    return str(root.with_name(f"{root.stem}.edit.{name}.usda"))


def add_edit(stage_path: str | os.PathLike, request: EditRequest) -> AddedEdit:
    """Write ``request`` as a new edit layer and insert it above the result it edits.

    Every check runs before the first write; the composed stage is read back afterwards.
    """
    stage = open_stage(stage_path)
    target = _target(stage, request.prim)
    _check_request(stage, target, request)
    keys = _resolve_keys(stage, target, request)
    dest = os.path.abspath(request.layer or default_edit_layer(stage, request.name))
    if Path(dest).suffix not in (".usda", ".usdc", ".usd"):
        raise OutputError(f"{dest}: an edit layer must be a .usda, .usdc or .usd file")
    if os.path.exists(dest):
        raise OutputError(f"{dest}: exists; give another --layer or remove it first")
    entries = layer_tree(stage.GetRootLayer())
    parent, index = _insertion_point(entries, target)
    writable(parent)

    layer = Sdf.Layer.CreateAnonymous(".usda")
    layer.timeCodesPerSecond = layer.framesPerSecond = stage.GetTimeCodesPerSecond()
    layer.customLayerData = {EDIT_MARK: {"name": request.name, "toolVersion": __version__}}
    prims = _edit_prims(target, request, keys)
    for path in prims:
        face = keys.face if target.face is not None and path == target.face.path else {}
        head = keys.head if target.head is not None and path == target.head.path else {}
        _write_edit_spec(layer, path, request, face, head)
    atomic_export(layer, dest)
    try:
        insert_sublayer(parent, index, dest)
    except BaseException:
        os.unlink(dest)
        raise
    _check_composed(stage_path, target, request.name, prims)
    return AddedEdit(name=request.name, layer=dest, inserted_into=parent.realPath, prims=prims,
                     ranges=list(request.ranges), face_keys=sorted(keys.face), head_keys=sorted(keys.head))


def _check_composed(stage_path, target: Target, name: str, prims: list[str]) -> None:
    """Read the edit back from the composed stage (the reader ``difface process`` uses)."""
    stage = open_stage(stage_path)
    n = len(target.face.rest) if target.face is not None else None
    for path in prims:
        prim = stage.GetPrimAtPath(path)
        if name not in edit_names(prim) or read_edit(prim, name, target.shot, n) is None:
            raise EditError(f"{path}: edit {name!r} does not compose on {stage.GetRootLayer().realPath}")


