"""Reading the composed stage with USD's own rules: what is drawn at a time code, and where.

Only `pxr` and numpy here. A `PreviewShot` wraps one opened stage (with a variant selection held in
its session layer, so no layer on disk is ever touched) and answers, per time code, the list of
`DrawMesh` to draw, each already in world space.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

# First, before any stage is opened: registers the difface schema plugin, which fails silently
# once the schema registry has been used in the process (see difface_usd.stage).
import difface_usd.stage  # noqa: F401
from difface_usd.errors import StageError
from difface_usd.polygons import fan_triangles
from pxr import Gf, Sdf, Usd, UsdGeom, UsdMedia

from .camera import ViewCamera, fitted_fov_y, frame_bounds

DRAWN_PURPOSES = (UsdGeom.Tokens.default_, UsdGeom.Tokens.render)  # never proxy or guide
DEFAULT_COLOR = np.array([0.55, 0.42, 0.36], np.float32)  # linear skin-ish grey for uncoloured meshes
HIGHLIGHT_COLOR = np.array([0.02, 0.45, 0.40], np.float32)  # linear teal: the regions asked for with highlight


@dataclass
class DrawMesh:
    path: str
    points: np.ndarray     # [N, 3] float32, world space
    triangles: np.ndarray  # [T, 3] int32
    colors: np.ndarray     # [N, 3] float32, linear RGB


def fan_triangulate(counts: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """Polygons (faceVertexCounts / faceVertexIndices) -> triangles [T, 3] int32, one fan per polygon.
    Faces with fewer than 3 vertices are dropped."""
    return fan_triangles(counts, indices).astype(np.int32)


def _per_vertex_colors(mesh: UsdGeom.Mesh, time: Usd.TimeCode, n_points: int,
                       counts: np.ndarray, indices: np.ndarray) -> np.ndarray:
    primvar = UsdGeom.PrimvarsAPI(mesh).GetPrimvar("displayColor")
    if not primvar or not primvar.HasAuthoredValue():
        return np.broadcast_to(DEFAULT_COLOR, (n_points, 3)).copy()
    values = primvar.ComputeFlattened(time)
    if values is None or len(values) == 0:
        return np.broadcast_to(DEFAULT_COLOR, (n_points, 3)).copy()
    values = np.asarray(values, np.float32).reshape(-1, 3)
    interp = primvar.GetInterpolation()
    if interp in (UsdGeom.Tokens.vertex, UsdGeom.Tokens.varying) and len(values) == n_points:
        return values.copy()
    if interp == UsdGeom.Tokens.uniform and len(values) == len(counts):
        per_corner = np.repeat(values, counts, axis=0)
    elif interp == UsdGeom.Tokens.faceVarying and len(values) == len(indices):
        per_corner = values
    else:  # constant, or a count that does not fit: use the first value
        return np.broadcast_to(values[0], (n_points, 3)).copy()
    # Per-face / per-corner colours are averaged onto the vertices they touch (a preview, not a shader).
    sums = np.stack([np.bincount(indices, per_corner[:, c], n_points) for c in range(3)], axis=1)
    hits = np.bincount(indices, minlength=n_points)[:, None]
    return np.where(hits > 0, sums / np.maximum(hits, 1), DEFAULT_COLOR).astype(np.float32)


def _to_world(points: np.ndarray, matrix: Gf.Matrix4d) -> np.ndarray:
    m = np.array(matrix, np.float64)
    return (points @ m[:3, :3] + m[3, :3]).astype(np.float32)


def drawable_prims(stage: Usd.Stage, time: Usd.TimeCode):
    """Yield the Mesh prims drawn at `time`: visible, purpose default/render, instance proxies
    included. Invisible or proxy/guide subtrees are pruned as a whole."""
    it = iter(Usd.PrimRange(stage.GetPseudoRoot(), Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)))
    for prim in it:
        imageable = UsdGeom.Imageable(prim)
        if not imageable:
            continue
        if (imageable.ComputeVisibility(time) == UsdGeom.Tokens.invisible
                or imageable.ComputePurpose() not in DRAWN_PURPOSES):
            it.PruneChildren()
            continue
        if prim.IsA(UsdGeom.Mesh):
            yield prim


class PreviewShot:
    """One composed stage opened for rendering, optionally with variant selections applied in
    its session layer (in memory only)."""

    def __init__(self, stage_path: str | Path, selections: dict[tuple[str, str], str] | None = None, *,
                 highlight: tuple[str, ...] = ()):
        self.path = str(stage_path)
        self.highlight = tuple(highlight)
        if not Path(self.path).is_file():
            raise StageError(f"{self.path}: stage file does not exist")
        try:
            self.stage = Usd.Stage.Open(self.path)
        except Exception as exc:  # pxr raises Tf.ErrorException with a long C++ trace
            raise StageError(f"{self.path}: cannot open stage ({str(exc).strip().splitlines()[-1]})") from None
        if self.stage is None:
            raise StageError(f"{self.path}: cannot open stage")
        self.selections = dict(selections or {})
        with Usd.EditContext(self.stage, self.stage.GetSessionLayer()):
            for (prim_path, set_name), variant in self.selections.items():
                self.variant_set(prim_path, set_name).SetVariantSelection(variant)
        self._topology: dict[str, tuple] = {}
        self._regions: dict[str, dict] = {}

    # --- time -------------------------------------------------------------------------------
    @property
    def time_codes_per_second(self) -> float:
        return float(self.stage.GetTimeCodesPerSecond())

    def frame_range(self) -> tuple[int, int]:
        """The stage's frames, start and end inclusive; a stage without a range is frame 0 only."""
        if not self.stage.HasAuthoredTimeCodeRange():
            return 0, 0
        return math.ceil(self.stage.GetStartTimeCode()), math.floor(self.stage.GetEndTimeCode())

    def dialogue(self, frames: list[int]) -> tuple[np.ndarray, int] | None:
        """(mono samples, rate) of the dialogue heard over `frames`, starting at the first frame
        (silence before the clip starts), from the stage's first SpatialAudio prim, resolved and
        placed in time by difface_usd.stage.audio. None when the stage has no such prim."""
        from difface_usd.stage.audio import read_shot_audio

        prims = [p for p in self.stage.Traverse(Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate))
                 if p.IsA(UsdMedia.SpatialAudio)]
        if not prims:
            return None
        audio = read_shot_audio(UsdMedia.SpatialAudio(prims[0]))
        rate = audio.sample_rate
        lead = int(round((frames[0] - audio.start) / self.time_codes_per_second * rate))  # clip samples before
        length = int(round(len(frames) / self.time_codes_per_second * rate))
        if lead >= 0:
            clip = audio.samples[lead:lead + length]
        else:
            clip = np.concatenate([np.zeros(-lead, np.float32), audio.samples])[:length]
        return (clip, rate) if len(clip) else None

    # --- geometry ---------------------------------------------------------------------------
    def meshes(self, frame: float) -> list[DrawMesh]:
        time = Usd.TimeCode(frame)
        xforms = UsdGeom.XformCache(time)
        out = []
        for prim in drawable_prims(self.stage, time):
            mesh = UsdGeom.Mesh(prim)
            points = mesh.GetPointsAttr().Get(time)
            if points is None or len(points) == 0:
                continue
            points = np.asarray(points, np.float32)
            counts, indices, triangles = self._triangles(prim, mesh, time)
            if len(triangles) == 0:
                continue
            if int(triangles.max()) >= len(points):
                raise StageError(f"{prim.GetPath()}: faceVertexIndices refer past the {len(points)} points")
            colors = _per_vertex_colors(mesh, time, len(points), counts, indices)
            for name in self.highlight:
                colors[self.regions(prim).get(name, [])] = HIGHLIGHT_COLOR
            out.append(DrawMesh(str(prim.GetPath()), _to_world(points, xforms.GetLocalToWorldTransform(prim)),
                                triangles, colors))
        return out

    def _triangles(self, prim: Usd.Prim, mesh: UsdGeom.Mesh, time: Usd.TimeCode):
        key = str(prim.GetPath())
        counts_attr, indices_attr = mesh.GetFaceVertexCountsAttr(), mesh.GetFaceVertexIndicesAttr()
        animated = counts_attr.ValueMightBeTimeVarying() or indices_attr.ValueMightBeTimeVarying()
        if animated or key not in self._topology:
            counts = np.asarray(counts_attr.Get(time) or [], np.int64)
            indices = np.asarray(indices_attr.Get(time) or [], np.int32)
            if counts.sum() != len(indices):
                raise StageError(f"{key}: faceVertexCounts sum to {counts.sum()} but there are "
                                 f"{len(indices)} faceVertexIndices")
            triangles = fan_triangulate(counts, indices)
            if mesh.GetOrientationAttr().Get(time) == UsdGeom.Tokens.leftHanded:
                triangles = triangles[:, ::-1].copy()
            self._topology[key] = (counts, indices, triangles)
        return self._topology[key]

    def regions(self, prim: Usd.Prim) -> dict[str, np.ndarray]:
        """The mesh's named regions (a bound character's from its binding, see
        ``difface_usd.stage.binding.mesh_regions``), read once per prim."""
        key = str(prim.GetPath())
        if key not in self._regions:
            from difface_usd.stage.binding import mesh_regions

            self._regions[key] = mesh_regions(prim)
        return self._regions[key]

    def check_highlight(self, frame: float) -> None:
        """Every highlighted region must exist on some mesh drawn at ``frame``."""
        found = {name for prim in drawable_prims(self.stage, Usd.TimeCode(frame)) for name in self.regions(prim)}
        missing = [name for name in self.highlight if name not in found]
        if missing:
            raise StageError(f"{self.path}: no mesh has a region '{missing[0]}' to highlight "
                             f"(regions here: {', '.join(sorted(found)) or 'none'})")

    def bounds(self, frames) -> tuple[np.ndarray, np.ndarray]:
        """World-aligned box around everything drawn over all `frames` (union of per-frame bounds)."""
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        cache = UsdGeom.BBoxCache(Usd.TimeCode(0), list(DRAWN_PURPOSES), useExtentsHint=False)
        for frame in frames:
            cache.SetTime(Usd.TimeCode(frame))
            box = cache.ComputeWorldBound(self.stage.GetPseudoRoot()).ComputeAlignedRange()
            if box.IsEmpty():
                continue
            lo = np.minimum(lo, np.array(box.GetMin()))
            hi = np.maximum(hi, np.array(box.GetMax()))
        if not np.all(np.isfinite(lo)):
            raise StageError(f"{self.path}: nothing to render (no visible mesh with points)")
        return lo, hi

    # --- camera -----------------------------------------------------------------------------
    def usd_camera(self, camera_path: str, frame: float, aspect: float) -> ViewCamera:
        prim = self.stage.GetPrimAtPath(camera_path) if Sdf.Path.IsValidPathString(camera_path) else None
        if not prim or not prim.IsA(UsdGeom.Camera):
            raise StageError(f"{self.path}: no UsdGeom.Camera at {camera_path}")
        cam = UsdGeom.Camera(prim).GetCamera(Usd.TimeCode(frame))
        if cam.projection != Gf.Camera.Perspective:
            raise StageError(f"{camera_path}: only perspective cameras are supported by the preview")
        tan_h = cam.horizontalAperture / (2.0 * cam.focalLength)
        tan_v = cam.verticalAperture / (2.0 * cam.focalLength)
        clip = cam.clippingRange
        return ViewCamera(np.array(cam.transform, np.float64), fitted_fov_y(tan_h, tan_v, aspect),
                          near=float(clip.min), far=float(clip.max), name=camera_path)

    # --- variants and provenance ------------------------------------------------------------
    def variant_set(self, prim_path: str, set_name: str) -> Usd.VariantSet:
        prim = self.stage.GetPrimAtPath(prim_path)
        if not prim or not prim.GetVariantSets().HasVariantSet(set_name):
            raise StageError(f"{self.path}: no variant set '{set_name}' on {prim_path}")
        return prim.GetVariantSets().GetVariantSet(set_name)

    def variant_sets(self, *, always: tuple[str, ...] = ()) -> list[tuple[str, str, list[str]]]:
        """(prim path, set name, variant names) of every variant set with 2+ variants, and of the
        sets named in ``always`` with any (a one-take result is a one-variant diffaceSample set)."""
        found = []
        for prim in self.stage.Traverse(Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)):
            sets = prim.GetVariantSets()
            for name in sets.GetNames():
                variants = list(sets.GetVariantSet(name).GetVariantNames())
                if len(variants) > 1 or (variants and name in always):
                    found.append((str(prim.GetPath()), name, variants))
        return found

    def selected_variants(self) -> str:
        """'/Prim{set=variant}' for every variant set on the stage (for metadata)."""
        parts = []
        for prim in self.stage.Traverse(Usd.TraverseInstanceProxies(Usd.PrimDefaultPredicate)):
            sets = prim.GetVariantSets()
            for name in sets.GetNames():
                parts.append(f"{prim.GetPath()}{{{name}={sets.GetVariantSet(name).GetVariantSelection()}}}")
        return " ".join(parts)

    def provenance(self) -> str:
        """JSON list of the customLayerData of every layer in the root layer stack that has any:
        where result layers record model, seed and audio hashes."""
        records = []
        for layer in self.stage.GetLayerStack(includeSessionLayers=False):
            data = dict(layer.customLayerData)
            if data:
                records.append({"layer": layer.realPath or layer.identifier, "customLayerData": data})
        return json.dumps(records, sort_keys=True, default=str)


Shot = PreviewShot   # the former name, kept for code written against it


def auto_camera(shots: list[PreviewShot], frames, aspect: float) -> ViewCamera:
    """The automatic framing of everything drawn over `frames` in all `shots` (the variants of
    one stage), fixed for the whole shot so frames and samples line up."""
    boxes = [shot.bounds(frames) for shot in shots]
    lo = np.min([b[0] for b in boxes], axis=0)
    hi = np.max([b[1] for b in boxes], axis=0)
    return frame_bounds(lo, hi, aspect, up_axis=UsdGeom.GetStageUpAxis(shots[0].stage))
