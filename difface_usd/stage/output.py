"""Where a result layer goes: choosing the path, refusing to clobber, where it can be attached."""
from __future__ import annotations

import os
from pathlib import Path

from pxr import Sdf, Usd

from difface_usd.errors import OutputError
from difface_usd.stage import names
from difface_usd.stage.edits import read_edits
from difface_usd.stage.layers import provenance, read_provenance
from difface_usd.stage.request import Target

USD_SUFFIXES = (".usdc", ".usda", ".usd")
OUTPUT_ROOTS_ENV = "DIFFACE_OUTPUT_ROOTS"


def same_file(layer: Sdf.Layer, path: str) -> bool:
    return bool(layer.realPath) and os.path.realpath(layer.realPath) == os.path.realpath(path)


def applied_edits(stage: Usd.Stage, exclude: str | None) -> set[str]:
    """Edit keys already applied by result layers in the stack (other than ``exclude``)."""
    applied = set()
    for layer in stage.GetLayerStack(includeSessionLayers=False):
        if exclude and same_file(layer, exclude):
            continue
        applied.update(str(k) for k in (provenance(layer) or {}).get("appliedEdits", []))
    return applied


def target_prim_objects(stage, target: Target):
    return [stage.GetPrimAtPath(p) for p in target.prims]


def n_vertices(target: Target) -> int | None:
    return len(target.face.rest) if target.face is not None else None


def result_layer_path(shot: str | os.PathLike, edits: list[str] = ()) -> Path:
    """Beside the shot: ``SHOT.difface.usdc``, or ``SHOT.difface.<edit>_<edit>.usdc`` for a layer
    that applies edits (sorted names)."""
    shot = Path(shot)
    return shot.with_name(f"{shot.stem}.difface.{'_'.join(sorted(edits))}.usdc" if edits else
                          f"{shot.stem}.difface.usdc")


def default_output(stage: Usd.Stage, targets: list[Target]) -> str:
    root = Path(stage.GetRootLayer().realPath)
    base = result_layer_path(root)
    applied = applied_edits(stage, exclude=str(base))
    pending = {e.name for t in targets
               for e in read_edits(target_prim_objects(stage, t), t.shot, n_vertices(t), applied)}
    return str(result_layer_path(root, sorted(pending)))


def output_roots(stage: Usd.Stage, extra: list[str] | tuple[str, ...] = ()) -> list[str]:
    """Folders an authored ``difface:outputLayer`` may write into: the shot's (the root layer's)
    folder, the facility's ``DIFFACE_OUTPUT_ROOTS`` (``os.pathsep``-separated) and ``extra``
    (``--output-root``), each with everything below it; symlinks resolved."""
    listed = os.environ.get(OUTPUT_ROOTS_ENV, "").split(os.pathsep) + list(extra)
    roots = [os.path.dirname(stage.GetRootLayer().realPath)] + [r for r in listed if r]
    return [os.path.realpath(r) for r in roots]


def check_output_root(path: str, roots: list[str], driver: str) -> None:
    """Refuse an authored output layer outside ``roots``: a shot file from many hands must not
    make difface write into /etc or another show's folders."""
    real = os.path.realpath(path)
    if not any(os.path.commonpath([real, root]) == root for root in roots):
        raise OutputError(f"{driver}.{names.OUTPUT_LAYER}: {path} lies outside the shot's folder {roots[0]} and "
                          f"the allowed output roots; allow it with --output-root DIR (or {OUTPUT_ROOTS_ENV}), "
                          "or give --output")


def choose_output(stage: Usd.Stage, targets: list[Target], output: str | None,
                  roots: list[str] | tuple[str, ...] = ()) -> str:
    """``output``, else the authored ``difface:outputLayer`` (inside :func:`output_roots`), else
    the default beside the root layer.

    One run writes one layer: targets authoring different output layers are processed separately
    (``--prim``).
    """
    authored = {t.driver: t.settings.output_layer for t in targets if t.settings.output_layer}
    if output is None and len(set(authored.values())) > 1:
        raise OutputError(f"{', '.join(authored)}: author different difface:outputLayer values; process them "
                          "one at a time with --prim, or give --output")
    if output is None and authored:
        driver, path = next(iter(authored.items()))
        check_output_root(path, output_roots(stage, roots), driver)
    path = output or next(iter(authored.values()), None) or default_output(stage, targets)
    path = os.path.abspath(path)
    if Path(path).suffix not in USD_SUFFIXES:
        raise OutputError(f"{path}: result layers must be {', '.join(USD_SUFFIXES)} files")
    return path


def check_output(stage: Usd.Stage, output: str) -> None:
    """Refuse to overwrite anything that is not one of our result layers; fail before sampling."""
    for layer in stage.GetUsedLayers():
        if same_file(layer, output) and provenance(layer) is None:
            raise OutputError(f"{output}: is a source layer of {stage.GetRootLayer().realPath}; refusing to write it")
    if os.path.exists(output) and read_provenance(output) is None:
        raise OutputError(f"{output}: exists and is not a difface result layer; refusing to overwrite it")
    folder = os.path.dirname(output)
    if not os.path.isdir(folder):
        raise OutputError(f"{output}: folder {folder} does not exist")
    if not os.access(folder, os.W_OK):
        raise OutputError(f"{output}: folder {folder} is not writable")


def attach_layer(stage, attach_to: str | None):
    if attach_to is None:
        return stage.GetRootLayer()
    for layer in stage.GetLayerStack(includeSessionLayers=False):
        if same_file(layer, attach_to):
            return layer
    raise OutputError(f"{attach_to}: not a layer of {stage.GetRootLayer().realPath}'s layer stack")


def stronger_layers(stage, target_layer) -> list:
    """Layers whose opinions beat a sublayer inserted at the top of ``target_layer``."""
    root = stage.GetRootLayer()
    return [target_layer] if target_layer is root else [root, target_layer]
