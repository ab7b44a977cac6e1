"""Does the composed stage show the result just written? The check after every write.

A result layer only helps if, on the composed stage, the strongest opinion of each target's
``points`` and ``xformOp:orient:difface`` comes from it. It may not: a layer above it authors
them, or (LIVRPS) an older layer below it authors them as direct opinions, which beat the
result's ``diffaceSample`` variant opinions. ``Attribute.GetPropertyStack`` tells which layer wins.
"""
from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from typing import Iterator

import numpy as np
from pxr import Sdf, Usd

from difface_usd.errors import OutputError
from difface_usd.stage import names
from difface_usd.stage.layers import provenance
from difface_usd.stage.writer import TargetResult, build_result_layer


@dataclass(frozen=True)
class Shadow:
    """``prop`` shows ``winner``'s opinion rather than the result layer's."""

    prop: str
    winner: str
    result: str
    reason: str

    def __str__(self) -> str:
        return f"{self.prop}: the composed stage shows the opinion in {self.winner}, not the result {self.result} ({self.reason})"


def strongest_layer(stage: Usd.Stage, prop: str, time: float | None) -> Sdf.Layer | None:
    """The layer of the strongest spec that holds a value for ``prop`` at ``time`` (None: default)."""
    attr = stage.GetAttributeAtPath(prop)
    if not attr:
        return None
    code = Usd.TimeCode.Default() if time is None else Usd.TimeCode(time)
    for spec in attr.GetPropertyStack(code):
        if spec.HasDefaultValue() or spec.layer.GetNumTimeSamplesForPath(spec.path):
            return spec.layer
    return None


def animated_properties(results: list[TargetResult]) -> list[tuple[str, float]]:
    """``(prim.property, first frame)`` of every animation the results write."""
    props = []
    for result in results:
        if result.face_path is not None and result.points is not None:     # None: blendShapes output only
            props.append((f"{result.face_path}.points", result.shot.start))
        if result.skel is not None:
            props.append((f"{result.skel.animation}.blendShapeWeights", result.shot.start))
        if result.head_path is not None:
            props.append((f"{result.head_path}.{names.ORIENT_OP}", result.shot.start))
    return props


def _same(layer: Sdf.Layer, other: Sdf.Layer) -> bool:
    return layer is other or layer.identifier == other.identifier or (
        bool(layer.realPath) and layer.realPath == other.realPath)


def _reason(stack: list[Sdf.Layer], winner: Sdf.Layer, result: Sdf.Layer) -> str:
    order = [layer.identifier for layer in stack]
    if winner.identifier in order and result.identifier in order and \
            order.index(winner.identifier) > order.index(result.identifier):
        return ("a direct opinion in a weaker layer beats the result's diffaceSample variant opinion (LIVRPS); "
                "remove that layer from the stack or process its shot again")
    return "it is a stronger layer than the result; attach the result above it"


def shadows(stage: Usd.Stage, result: Sdf.Layer, props: list[tuple[str, float]], name: str = "") -> list[Shadow]:
    """The properties whose strongest opinion on ``stage`` does not come from ``result`` (``name``)."""
    stack = stage.GetLayerStack(includeSessionLayers=False)
    found = []
    for prop, time in props:
        winner = strongest_layer(stage, prop, time)
        if winner is not None and not _same(winner, result):
            found.append(Shadow(prop, winner.realPath or winner.identifier,
                                name or result.realPath or result.identifier, _reason(stack, winner, result)))
    return found


def _entry_for(stage: Usd.Stage, path: str) -> tuple[Sdf.Layer, int] | None:
    """(layer, index) of the subLayerPaths entry of the stage's layer stack that names ``path``."""
    want = os.path.realpath(path)
    for layer in stage.GetLayerStack(includeSessionLayers=False):
        for i, entry in enumerate(layer.subLayerPaths):
            resolved = layer.ComputeAbsolutePath(entry)
            if resolved and os.path.realpath(resolved) == want:
                return layer, i
    return None


@contextlib.contextmanager
def placed(stage: Usd.Stage, layer: Sdf.Layer, output: str, attach_layer: Sdf.Layer) -> Iterator[Usd.Stage]:
    """A fresh composed view of ``stage`` with ``layer`` where the result ``output`` sits (or
    would sit: the top of ``attach_layer``'s subLayers). In memory only, undone on exit."""
    entry = _entry_for(stage, output)
    host, index = entry if entry else (attach_layer, None)
    if index is None:
        host.subLayerPaths.insert(0, layer.identifier)
    else:
        original = host.subLayerPaths[index]
        host.subLayerPaths[index] = layer.identifier
    try:
        yield Usd.Stage.Open(stage.GetRootLayer())
    finally:
        if index is None:
            del host.subLayerPaths[0]
        else:
            host.subLayerPaths[index] = original


def hidden(stage: Usd.Stage, layer: Sdf.Layer, *, output: str, attach_layer: Sdf.Layer,
           results: list[TargetResult]) -> list[Shadow]:
    """What of ``results`` (written as ``layer``, to be ``output``) the composed stage would not show."""
    with placed(stage, layer, output, attach_layer) as view:
        return shadows(view, layer, animated_properties(results), name=output)


def hidden_before_sampling(stage: Usd.Stage, targets, *, output: str, attach_layer: Sdf.Layer) -> list[Shadow]:
    """:func:`hidden` for a one-frame stand-in of the result: the same check, before sampling."""
    results = probe_results(targets)
    probe = build_result_layer(results, stage.GetTimeCodesPerSecond(), {})
    return hidden(stage, probe, output=output, attach_layer=attach_layer, results=results)


def check_before_sampling(stage: Usd.Stage, targets, *, output: str, attach_layer: Sdf.Layer,
                          attach: bool) -> list[str]:
    """Would the composed stage show this result? Refused (``OutputError``) when attaching, else warned."""
    found = hidden_before_sampling(stage, targets, output=output, attach_layer=attach_layer)
    if found and attach:
        raise OutputError(str(found[0]))
    return [str(s) for s in found]


def check_after_writing(stage: Usd.Stage, results: list[TargetResult], *, output: str, attach_layer: Sdf.Layer,
                        attach: bool) -> list[str]:
    """The same on the layer just written: the composed stage shows it (an error when attached)."""
    found = hidden(stage, Sdf.Layer.FindOrOpen(output), output=output, attach_layer=attach_layer, results=results)
    if found and attach:
        raise OutputError(f"{found[0]}; the result was written and attached but does not show")
    return [str(s) for s in found]


def probe_results(targets) -> list[TargetResult]:
    """One-frame, finite stand-ins of what ``targets`` will write (rest pose, no rotation, every
    take): built with the real writer, they compose exactly like the result will, before sampling."""
    from difface_usd.stage.timing import ShotTiming

    results = []
    for target in targets:
        shot, takes = ShotTiming(target.shot.start, 1, target.shot.tcps), target.settings.samples
        result = TargetResult(shot)
        if target.face is not None:
            result.face_path = target.face.path
            result.points = np.repeat(target.face.rest[None, None], takes, axis=0)
        if target.head is not None:
            result.head_path, result.pivot, result.head_ops = target.head.path, target.head.pivot, target.head.own_ops
            result.orient = np.tile(np.array([1, 0, 0, 0], np.float32), (takes, 1, 1))
        results.append(result)
    return results


def result_layers_for(stage: Usd.Stage, driver: str) -> list[Sdf.Layer]:
    """Result layers of the stack holding ``driver``'s result, strongest (newest) first."""
    return [layer for layer in stage.GetLayerStack(includeSessionLayers=False)
            if driver in ((provenance(layer) or {}).get("targets") or {})]

