"""Write a result layer: core schemas only, ``over`` specs, Sdf-level for speed (no stage needed).

Per target: time-sampled ``points`` and ``extent`` on the face mesh; on the head, the pivot
translate, ``xformOp:orient:difface`` samples and the inverse pivot appended to the prim's own
op order. The samples (one or more) are the variants of the set ``diffaceSample`` (``sample0`` selected).
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from pxr import Gf, Sdf, Vt

from difface_usd.errors import OutputError
from difface_usd.stage import names
from difface_usd.stage.layers import atomic_export
from difface_usd.stage.skel_writer import SkelResult, bind_animation, write_animation
from difface_usd.stage.timing import ShotTiming


@dataclass
class TargetResult:
    """One target's animation on its shot's frames, one entry per sample."""

    shot: ShotTiming
    face_path: str | None = None
    points: np.ndarray | None = None      # [S, N, V, 3] float32
    head_path: str | None = None
    orient: np.ndarray | None = None      # [S, N, 4] (w, x, y, z)
    pivot: np.ndarray | None = None       # [3]
    head_ops: list[str] | None = None     # the head's own op order
    skel: SkelResult | None = None        # blendshape weights (points is None for output "blendShapes")
    fold_guard: dict | None = None        # what the fold guard changed on a bound mesh (characters.folds)

    @property
    def samples(self) -> int:
        return next(len(a) for a in (self.points, self.orient, self.skel and self.skel.weights) if a is not None)

    @property
    def host(self) -> Sdf.Path:
        """Where the variant set lives: the head (an ancestor of the face) or the lone prim."""
        return Sdf.Path(self.head_path or self.face_path)


def _write_points(layer: Sdf.Layer, spec_path: Sdf.Path, times: np.ndarray, points: np.ndarray) -> None:
    spec = Sdf.CreatePrimInLayer(layer, spec_path)
    pts = Sdf.AttributeSpec(spec, "points", Sdf.ValueTypeNames.Point3fArray)
    ext = Sdf.AttributeSpec(spec, "extent", Sdf.ValueTypeNames.Float3Array)
    extents = np.stack([points.min(axis=1), points.max(axis=1)], axis=1)   # == Mesh.ComputeExtent
    for t, frame, extent in zip(times, points, extents):
        layer.SetTimeSample(pts.path, float(t), Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(frame)))
        layer.SetTimeSample(ext.path, float(t), Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(extent)))


def _write_orient(layer: Sdf.Layer, spec_path: Sdf.Path, times: np.ndarray, quats: np.ndarray) -> None:
    spec = Sdf.CreatePrimInLayer(layer, spec_path)
    orient = Sdf.AttributeSpec(spec, names.ORIENT_OP, Sdf.ValueTypeNames.Quatf)
    for t, q in zip(times, quats.astype(np.float64)):
        layer.SetTimeSample(orient.path, float(t), Gf.Quatf(q[0], Gf.Vec3f(*q[1:])))


def _write_head_ops(layer: Sdf.Layer, result: TargetResult) -> None:
    spec = Sdf.CreatePrimInLayer(layer, result.head_path)
    pivot = Sdf.AttributeSpec(spec, names.PIVOT_OP, Sdf.ValueTypeNames.Float3)
    pivot.default = Gf.Vec3f(*map(float, result.pivot))
    order = Sdf.AttributeSpec(spec, "xformOpOrder", Sdf.ValueTypeNames.TokenArray, Sdf.VariabilityUniform)
    order.default = Vt.TokenArray(list(result.head_ops) + list(names.RESULT_OPS))


def _sample_root(layer: Sdf.Layer, result: TargetResult, sample: int) -> Sdf.Path:
    """The path under which sample ``sample`` of ``result`` is written (inside its variant).

    One take is a variant too: were it a direct opinion, it would beat (LIVRPS) the variant
    opinions of a newer multi-take result sublayered above it, and the reverse would hide an
    older result's takes only by luck. Written the same way, the stronger (newer) layer wins.
    """
    host = Sdf.CreatePrimInLayer(layer, result.host)
    if names.VARIANT_SET not in host.variantSets:
        Sdf.VariantSetSpec(host, names.VARIANT_SET)
        host.variantSetNameList.prependedItems.append(names.VARIANT_SET)
        host.variantSelections[names.VARIANT_SET] = names.variant_name(0)
    Sdf.VariantSpec(host.variantSets[names.VARIANT_SET], names.variant_name(sample))
    return result.host.AppendVariantSelection(names.VARIANT_SET, names.variant_name(sample))


def _in_sample(root: Sdf.Path, host: Sdf.Path, prim: str) -> Sdf.Path:
    return Sdf.Path(prim).ReplacePrefix(host, root)


def check_finite_result(result: TargetResult) -> None:
    """The last guard: never write NaN or infinite points, extents (from the points) or rotations."""
    for prim, values, what in ((result.face_path, result.points, "points"), (result.head_path, result.orient,
                                                                             "rotations")):
        if values is not None and not np.all(np.isfinite(values)):
            raise OutputError(f"{prim}: the synthesized {what} hold NaN or infinite values; refusing to write "
                              "them (check the model and the sampling settings)")


def layer_data(value):
    """``value`` as customLayerData can store it: no None, typed arrays for lists, double[] for a
    float numpy array (empty too: an empty list would be written as string[])."""
    if isinstance(value, np.ndarray) and value.dtype.kind == "f":
        return Vt.DoubleArray(value.astype(np.float64).tolist())
    if isinstance(value, dict):
        return {str(k): layer_data(v) for k, v in value.items() if v is not None}
    if isinstance(value, (list, tuple)):
        if all(isinstance(v, str) for v in value):
            return Vt.StringArray([str(v) for v in value])
        return Vt.DoubleArray([float(v) for v in value])
    return value


def build_result_layer(results: list[TargetResult], tcps: float, provenance: dict) -> Sdf.Layer:
    layer = Sdf.Layer.CreateAnonymous("difface_result.usdc")
    # Without these a 30 tcps stage would read a 24 tcps default and retime every sample.
    layer.timeCodesPerSecond = layer.framesPerSecond = tcps
    layer.startTimeCode = min(r.shot.start for r in results)
    layer.endTimeCode = max(r.shot.end for r in results)
    layer.customLayerData = {names.PROVENANCE_KEY: layer_data(provenance)}
    for result in results:
        check_finite_result(result)
    with Sdf.ChangeBlock():
        for result in results:
            times = result.shot.times
            if result.head_path is not None:
                _write_head_ops(layer, result)
            if result.skel is not None and result.skel.bind:
                bind_animation(layer, result.skel)
            for s in range(result.samples):
                root = _sample_root(layer, result, s)
                if result.face_path is not None and result.points is not None:
                    _write_points(layer, _in_sample(root, result.host, result.face_path), times, result.points[s])
                if result.skel is not None:
                    write_animation(layer, _in_sample(root, result.host, result.skel.animation), result.skel, s, times)
                if result.head_path is not None:
                    _write_orient(layer, _in_sample(root, result.host, result.head_path), times, result.orient[s])
    return layer


def write_result_layer(path: str | os.PathLike, results: list[TargetResult], tcps: float,
                       provenance: dict) -> None:
    """Build the result layer and write it atomically to ``path`` (``.usdc`` recommended)."""
    atomic_export(build_result_layer(results, tcps, provenance), path)
