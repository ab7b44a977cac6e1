"""List, disable, enable and remove the edits of a shot (``difface edit list|disable|enable|remove``).

Disabling or removing an edit also detaches the result layers that applied it and every result
layer above them for the same target (they carry its frames); ``difface process --attach`` then
re-applies the edits that are still enabled. Only edit layers ``difface edit add`` wrote (marked
``diffaceEdit`` in their ``customLayerData``) are written; files are never deleted.
"""
from __future__ import annotations

import os
from dataclasses import dataclass

from pxr import Sdf, Usd

from difface_usd.errors import EditError
from difface_usd.stage import names
from difface_usd.stage.edit_authoring import EDIT_MARK
from difface_usd.stage.edit_stack import (StackEntry, all_prims, api_layer, detach, edit_instances, layer_tree,
                                          results_for, writable)
from difface_usd.stage.edits import edit_names, read_edit
from difface_usd.stage.layers import atomic_export, provenance
from difface_usd.stage.request import Target, find_targets
from difface_usd.stage.stage_io import open_stage


@dataclass
class EditInfo:
    prim: str
    name: str
    layer: str | None                 # the layer that applies the API (None: not found)
    enabled: bool
    part: str
    ranges: list[tuple[float, float]]
    face_keys: list[float]
    head_keys: list[float]
    applied_by: list[str]             # result layers in the stack that applied it as it is now
    stale_in: list[str]               # result layers that applied an older version of it

    def as_dict(self) -> dict:
        return {"prim": self.prim, "name": self.name, "layer": self.layer, "enabled": self.enabled,
                "part": self.part, "ranges": [list(r) for r in self.ranges], "faceKeys": self.face_keys,
                "headKeys": self.head_keys, "appliedBy": self.applied_by, "staleIn": self.stale_in}


def _time_samples(prim: Usd.Prim, name: str, prop: str) -> list[float]:
    attr = prim.GetAttribute(names.edit_attr(name, prop))
    return [float(t) for t in attr.GetTimeSamples()] if attr else []


def _applied_keys(entries: list[StackEntry]) -> list[tuple[str, list[str]]]:
    return [(e.layer.realPath or e.layer.identifier, [str(k) for k in (provenance(e.layer) or {}).get("appliedEdits", [])])
            for e in entries if provenance(e.layer) is not None]


def list_edits(stage_path: str | os.PathLike) -> list[EditInfo]:
    """Every edit on the stage's targets, enabled or not, with where it lives and who applied it."""
    stage = open_stage(stage_path)
    applied = _applied_keys(layer_tree(stage.GetRootLayer()))
    infos = []
    for target in find_targets(stage):
        n = len(target.face.rest) if target.face is not None else None
        for path in target.prims:
            prim = stage.GetPrimAtPath(path)
            for name in edit_names(prim):
                infos.append(_edit_info(prim, name, target, n, applied))
    return infos


def _edit_info(prim: Usd.Prim, name: str, target: Target, n: int | None, applied) -> EditInfo:
    attr = lambda prop: prim.GetAttribute(names.edit_attr(name, prop))  # noqa: E731
    enabled = bool(attr("enabled").Get())
    edit = read_edit(prim, name, target.shot, n) if enabled else None
    prefix = f"{prim.GetPath()}:{name}:"
    applied_by = [layer for layer, keys in applied if edit is not None and edit.key in keys]
    stale = [layer for layer, keys in applied if layer not in applied_by and any(k.startswith(prefix) for k in keys)]
    layer = api_layer(prim, name)
    return EditInfo(prim=str(prim.GetPath()), name=name,
                    layer=(layer.realPath or layer.identifier) if layer else None, enabled=enabled,
                    part=str(attr("part").Get()), ranges=[(float(a), float(b)) for a, b in attr("ranges").Get() or []],
                    face_keys=_time_samples(prim, name, "points"), head_keys=_time_samples(prim, name, "orient"),
                    applied_by=applied_by, stale_in=stale)


@dataclass
class EditChange:
    name: str
    action: str                       # disabled | enabled | removed
    prims: list[str]
    layers_written: list[str]
    detached: list[str]               # result (and, for remove, edit) layers taken out of the stack

    def as_dict(self) -> dict:
        return {"name": self.name, "action": self.action, "prims": self.prims,
                "layersWritten": self.layers_written, "detached": self.detached}


def _find_edit(stage: Usd.Stage, name: str, prim: str | None) -> list[tuple[Target, Usd.Prim]]:
    found = [(t, stage.GetPrimAtPath(p)) for t in find_targets(stage) for p in t.prims
             if (prim is None or p == prim) and name in edit_names(stage.GetPrimAtPath(p))]
    if not found:
        raise EditError(f"{prim or stage.GetRootLayer().realPath}: no edit named {name!r} (difface edit list)")
    return found


def _own_edit_layer(prim: Usd.Prim, name: str) -> Sdf.Layer:
    layer = api_layer(prim, name)
    if layer is None or EDIT_MARK not in layer.customLayerData:
        where = layer.realPath if layer is not None else str(prim.GetPath())
        raise EditError(f"{where}: edit {name!r} was not written by `difface edit add`; change that layer by hand")
    return writable(layer)


def _stale_results(entries: list[StackEntry], hits: list[tuple[Target, Usd.Prim]], name: str) -> list[StackEntry]:
    """Result layers that applied edit ``name`` on these prims, and every result above them for
    the same targets (they were computed on top of its frames)."""
    stale = []
    for target, prim in hits:
        results = results_for(entries, target.driver)
        prefix = f"{prim.GetPath()}:{name}:"
        applied = [i for i, e in enumerate(results)
                   if any(str(k).startswith(prefix) for k in provenance(e.layer).get("appliedEdits", []))]
        if applied:
            stale += [e for e in results[: max(applied) + 1] if e not in stale]
    return stale


def set_enabled(stage_path: str | os.PathLike, name: str, enabled: bool, prim: str | None = None) -> EditChange:
    """Write ``difface:edit:<name>:enabled`` in the edit's own layer. Disabling detaches the results
    that applied it (and those above them); enabling makes it pending for ``difface process``."""
    stage = open_stage(stage_path)
    hits = _find_edit(stage, name, prim)
    layers = {}
    for _, p in hits:
        layer = _own_edit_layer(p, name)
        layers.setdefault(layer.identifier, (layer, []))[1].append(p.GetPath())
    entries = layer_tree(stage.GetRootLayer())
    stale = _stale_results(entries, hits, name) if not enabled else []
    written = []
    for layer, paths in layers.values():
        for path in paths:
            spec = layer.GetPrimAtPath(path) or Sdf.CreatePrimInLayer(layer, path)
            attr_path = path.AppendProperty(names.edit_attr(name, "enabled"))
            attr = layer.GetAttributeAtPath(attr_path) or Sdf.AttributeSpec(
                spec, names.edit_attr(name, "enabled"), Sdf.ValueTypeNames.Bool, Sdf.VariabilityUniform)
            attr.default = enabled
        atomic_export(layer, layer.realPath)
        written.append(layer.realPath)
    detached = detach(stale)
    _check_after(stage_path, [str(p.GetPath()) for _, p in hits], name, enabled, detached)
    parents = [e.parent.realPath for e in stale]
    return EditChange(name, "enabled" if enabled else "disabled", [str(p.GetPath()) for _, p in hits],
                      list(dict.fromkeys(written + parents)), detached)


def _check_after(stage_path, prims: list[str], name: str, enabled: bool, detached: list[str]) -> None:
    """Read the composed stage back: the edit has the state just written, the detached layers are gone."""
    stage = open_stage(stage_path)
    for path in prims:
        attr = stage.GetPrimAtPath(path).GetAttribute(names.edit_attr(name, "enabled"))
        if bool(attr.Get()) != enabled:
            layer = attr.GetPropertyStack()[0].layer
            raise EditError(f"{path}: {attr.GetName()} stays {not enabled}: {layer.realPath or layer.identifier} "
                            "authors it above the edit's own layer")
    used = {os.path.realpath(layer.realPath) for layer in stage.GetUsedLayers() if layer.realPath}
    still = [p for p in detached if os.path.realpath(p) in used]
    if still:
        raise EditError(f"{still[0]}: still in the layer stack of {stage.GetRootLayer().realPath} after detaching it")


def remove_edit(stage_path: str | os.PathLike, name: str, prim: str | None = None) -> EditChange:
    """Take the edit's layer and the results that applied it (and those above them) out of the
    stack. The files stay on disk. Only an edit layer ``difface edit add`` wrote, holding only
    this edit, can be removed this way."""
    stage = open_stage(stage_path)
    hits = _find_edit(stage, name, prim)
    entries = layer_tree(stage.GetRootLayer())
    own = {_own_edit_layer(p, name).identifier for _, p in hits}
    edit_entries = [e for e in entries if e.layer.identifier in own]
    for e in edit_entries:
        others = {n for spec_prim in all_prims(e.layer) for n in edit_instances(spec_prim)} - {name}
        if others:
            raise EditError(f"{e.layer.realPath}: also holds edits {', '.join(sorted(others))}; disable this one instead")
    stale = _stale_results(entries, hits, name)
    taken = stale + [e for e in edit_entries if e not in stale]
    parents = sorted({e.parent.realPath for e in taken})
    return EditChange(name, "removed", [str(p.GetPath()) for _, p in hits], parents, detach(taken))
