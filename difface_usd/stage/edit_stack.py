"""Where edits and results sit in a shot's layer stack: which layer sublayers which, which result
layers hold a target, which layer applies an edit; inserting and detaching sublayers (each
parent rewritten atomically through ``atomic_export``)."""
from __future__ import annotations

from dataclasses import dataclass

from pxr import Sdf, Usd

from difface_usd.stage import names
from difface_usd.stage.layers import atomic_export, check_attachable, provenance, relative_asset_path


@dataclass(frozen=True)
class StackEntry:
    layer: Sdf.Layer
    parent: Sdf.Layer | None          # the layer whose subLayerPaths lists it (None: the root)
    index: int                        # its position there


def layer_tree(root: Sdf.Layer) -> list[StackEntry]:
    """Every layer of the root layer stack, strongest first, with the layer that sublayers it."""
    entries = [StackEntry(root, None, 0)]

    def walk(layer: Sdf.Layer) -> None:
        for i, path in enumerate(layer.subLayerPaths):
            child = Sdf.Layer.FindOrOpen(layer.ComputeAbsolutePath(path))
            if child is not None:
                entries.append(StackEntry(child, layer, i))
                walk(child)

    walk(root)
    return entries


def results_for(entries: list[StackEntry], driver: str) -> list[StackEntry]:
    """Result layers (difface provenance) holding ``driver``'s target, strongest first."""
    return [e for e in entries if driver in ((provenance(e.layer) or {}).get("targets") or {})]


def writable(layer: Sdf.Layer) -> Sdf.Layer:
    check_attachable(layer)
    return layer


def insert_sublayer(parent: Sdf.Layer, index: int, path: str) -> None:
    parent.subLayerPaths.insert(index, relative_asset_path(parent, path))
    try:
        atomic_export(parent, parent.realPath)
    except BaseException:
        del parent.subLayerPaths[index]
        raise
    parent.Reload(force=True)



def api_layer(prim: Usd.Prim, name: str) -> Sdf.Layer | None:
    token = f"{names.EDIT_API}:{name}"
    for spec in prim.GetPrimStack():
        ops = spec.GetInfo("apiSchemas") if spec.HasInfo("apiSchemas") else None
        if ops is not None and token in [*ops.prependedItems, *ops.appendedItems, *ops.explicitItems, *ops.addedItems]:
            return spec.layer
    return None


def detach(entries: list[StackEntry]) -> list[str]:
    """Take these layers out of their parents' subLayerPaths (each parent rewritten atomically)."""
    by_parent: dict[str, tuple[Sdf.Layer, list[int]]] = {}
    for e in entries:
        parent = writable(e.parent)
        by_parent.setdefault(parent.identifier, (parent, []))[1].append(e.index)
    for parent, indices in by_parent.values():
        for i in sorted(indices, reverse=True):
            del parent.subLayerPaths[i]
        atomic_export(parent, parent.realPath)
        parent.Reload(force=True)
    return [e.layer.realPath for e in entries]


def all_prims(layer: Sdf.Layer) -> list[Sdf.PrimSpec]:
    found = []
    layer.Traverse(Sdf.Path.absoluteRootPath, lambda p: found.append(layer.GetPrimAtPath(p)) if p.IsPrimPath() else None)
    return found


def edit_instances(spec: Sdf.PrimSpec) -> list[str]:
    if not spec.HasInfo("apiSchemas"):
        return []
    ops = spec.GetInfo("apiSchemas")
    prefix = names.EDIT_API + ":"
    return [t[len(prefix):] for t in [*ops.prependedItems, *ops.appendedItems, *ops.explicitItems] if t.startswith(prefix)]
