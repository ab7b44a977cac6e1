"""Read DiffaceEditAPI instances and turn them into per-part plans on the shot's frames.

An edit regenerates its ranges (the whole shot when it has none) and meets its keyframes
exactly; every other frame keeps the current composed animation bit for bit. Edits a result
layer in the stack has already applied (listed in its provenance) are not applied again, so
chains of edits in separate edit layers compose.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass, field

import numpy as np
from pxr import Usd

from difface_usd.errors import EditError
from difface_usd.limits import check_finite
from difface_usd.stage import names
from difface_usd.stage.timing import ShotTiming
from difface_usd.stage.tokens import check_token


@dataclass
class Edit:
    prim: str
    name: str
    part: str                                   # face | head | both
    ranges: list[tuple[float, float]]
    face_keys: dict[int, np.ndarray] = field(default_factory=dict)   # shot frame -> [V, 3]
    head_keys: dict[int, np.ndarray] = field(default_factory=dict)   # shot frame -> quat (w, x, y, z)

    @property
    def key(self) -> str:
        """Identity of this edit's content: a changed edit is applied again."""
        h = hashlib.sha256(f"{self.part}|{self.ranges}".encode())
        for keys in (self.face_keys, self.head_keys):
            for k in sorted(keys):
                h.update(k.to_bytes(8, "little", signed=True) + np.ascontiguousarray(keys[k], "<f4").tobytes())
        return f"{self.prim}:{self.name}:{h.hexdigest()[:16]}"

    def regenerates(self, part: str) -> bool:
        return self.part in (part, "both")


def edit_names(prim: Usd.Prim) -> list[str]:
    prefix = names.EDIT_API + ":"
    return [s[len(prefix):] for s in prim.GetAppliedSchemas() if s.startswith(prefix)]


def _keys(prim: Usd.Prim, attr_name: str, shot: ShotTiming, convert) -> dict[int, np.ndarray]:
    attr = prim.GetAttribute(attr_name)
    keys = {}
    if not attr:
        return keys
    for time in attr.GetTimeSamples():
        frame = shot.frame_of(time)
        if frame is None:
            raise EditError(f"{prim.GetPath()}.{attr_name}: keyframe at time {time:g} is outside the shot "
                            f"(frames {shot.start:g}-{shot.end:g}) or between its frames")
        value = convert(attr.Get(time))
        check_finite(value, f"{prim.GetPath()}.{attr_name}", f"the keyframe at time {time:g}", EditError)
        keys[frame] = value
    return keys


def _quat(value) -> np.ndarray:
    return np.array([value.GetReal(), *value.GetImaginary()], dtype=np.float32)


def read_edit(prim: Usd.Prim, name: str, shot: ShotTiming, n_vertices: int | None) -> Edit | None:
    """The edit ``name`` on ``prim``, or None when disabled."""
    attr = lambda prop: prim.GetAttribute(names.edit_attr(name, prop))  # noqa: E731
    if not attr("enabled").Get():
        return None
    where = f"{prim.GetPath()}.{names.edit_attr(name, 'ranges')}"
    ranges = []
    for first, last in attr("ranges").Get() or []:
        if not (math.isfinite(first) and math.isfinite(last)):
            raise EditError(f"{where}: range ({first!r}, {last!r}) is not a pair of finite frame numbers")
        if last < first:
            raise EditError(f"{where}: range ({first:g}, {last:g}) ends before it starts")
        if last < shot.start or first > shot.end:
            raise EditError(f"{where}: range ({first:g}, {last:g}) is outside the shot "
                            f"(frames {shot.start:g}-{shot.end:g})")
        ranges.append((float(first), float(last)))
    part = check_token(str(attr("part").Get()), schema=names.EDIT_API, prop="part",
                       where=f"{prim.GetPath()}.{names.edit_attr(name, 'part')}", error=EditError)
    face_keys = _keys(prim, names.edit_attr(name, "points"), shot, lambda v: np.asarray(v, np.float32))
    for frame, points in face_keys.items():
        if n_vertices is not None and points.shape != (n_vertices, 3):
            raise EditError(f"{prim.GetPath()}.{names.edit_attr(name, 'points')}: keyframe at time "
                            f"{shot.start + frame:g} has {len(points)} points, the mesh has {n_vertices}")
    head_keys = _keys(prim, names.edit_attr(name, "orient"), shot, _quat)
    for frame, quat in head_keys.items():
        if not np.any(quat):                       # (0, 0, 0, 0) is no rotation at all
            raise EditError(f"{prim.GetPath()}.{names.edit_attr(name, 'orient')}: keyframe at time "
                            f"{shot.start + frame:g} is the zero quaternion, not a rotation")
    return Edit(str(prim.GetPath()), name, part, ranges, face_keys=face_keys, head_keys=head_keys)


def read_edits(prims: list[Usd.Prim], shot: ShotTiming, n_vertices: int | None, applied: set[str]) -> list[Edit]:
    """Enabled edits on ``prims`` that no result layer in the stack has applied yet."""
    edits = []
    for prim in prims:
        for name in edit_names(prim):
            edit = read_edit(prim, name, shot, n_vertices)
            if edit is not None and edit.key not in applied:
                edits.append(edit)
    return edits


@dataclass
class PartPlan:
    """What to regenerate of one part (face or head) on the shot's frames."""

    regenerate: np.ndarray                      # [N] bool, True = sample anew
    keys: dict[int, np.ndarray]                 # shot frame -> exact value to meet
    current: np.ndarray | None                  # [N, ...] the composed animation to keep, None = none


def plan_part(edits: list[Edit], part: str, shot: ShotTiming, current: np.ndarray | None) -> PartPlan | None:
    """Combine the edits that touch ``part``. A part no edit touches is kept as it is (None when
    there is nothing to keep: then it is sampled in full)."""
    relevant = [e for e in edits if e.regenerates(part) or (e.face_keys if part == "face" else e.head_keys)]
    regenerate = np.zeros(shot.n_frames, dtype=bool)
    if not relevant:
        return PartPlan(regenerate, {}, current) if current is not None else None
    keys: dict[int, np.ndarray] = {}
    times = shot.times
    for edit in relevant:
        if edit.regenerates(part):
            if not edit.ranges:
                regenerate[:] = True
            for first, last in edit.ranges:
                regenerate |= (times >= first - 1e-6) & (times <= last + 1e-6)
        keys.update(edit.face_keys if part == "face" else edit.head_keys)
    if current is None:          # nothing to keep: the whole part is sampled, keys still met
        regenerate[:] = True
    return PartPlan(regenerate, keys, current)
