"""Layer file handling: atomic writes, attaching result layers, reading their provenance."""
from __future__ import annotations

import os
from pathlib import Path

from pxr import Sdf, Tf

from difface_usd.atomic import replacing
from difface_usd.errors import OutputError
from difface_usd.stage import names


def atomic_export(layer: Sdf.Layer, dest: str | os.PathLike) -> None:
    """Write ``layer`` to ``dest`` via a temporary file in the same folder and a rename.

    Readers never see a half-written file, and a failed write leaves nothing behind.
    """
    dest = Path(dest).absolute()
    with replacing(dest) as tmp:
        if not layer.Export(str(tmp)):
            raise OutputError(f"{dest}: USD could not write the layer")
    loaded = Sdf.Layer.Find(str(dest))
    if loaded is not None and loaded is not layer:
        loaded.Reload(force=True)


def provenance(layer: Sdf.Layer) -> dict | None:
    """The difface provenance of a result layer, None for any other layer."""
    data = layer.customLayerData.get(names.PROVENANCE_KEY)
    return dict(data) if data is not None else None


def engine_record(engine_provenance: dict) -> dict:
    """The engine's provenance (``Synthesis.provenance``) as a result layer stores it: camelCase
    keys like every other key of the layer's record, and without the engine's hash of the decoded
    samples (the record's ``audioHash`` identifies the audio, once)."""
    return {_camel(k): engine_record(v) if isinstance(v, dict) else v
            for k, v in engine_provenance.items() if k != "audio_sha256"}


def _camel(key: str) -> str:
    head, *rest = key.split("_")
    return head + "".join(word[:1].upper() + word[1:] for word in rest)


def read_provenance(path: str | os.PathLike) -> dict | None:
    if not os.path.isfile(path):
        return None
    try:
        layer = Sdf.Layer.FindOrOpen(str(path))
    except Tf.ErrorException:                 # a file that only has a USD suffix (text, truncated crate)
        return None
    return provenance(layer) if layer is not None else None


def relative_asset_path(target: Sdf.Layer, path: str | os.PathLike, base: Path | None = None) -> str:
    """``path`` written relative to ``target``'s folder (or ``base``, for a layer not yet on disk)."""
    path = Path(path).absolute()
    base = base or Path(target.realPath).parent
    try:
        rel = os.path.relpath(path, base)
    except ValueError:                                        # other drive on Windows
        return path.as_posix()
    return "./" + Path(rel).as_posix() if not rel.startswith("..") else Path(rel).as_posix()


def is_attached(target: Sdf.Layer, path: str | os.PathLike) -> bool:
    want = os.path.realpath(path)
    return any(os.path.realpath(target.ComputeAbsolutePath(p)) == want for p in target.subLayerPaths)


def check_attachable(target: Sdf.Layer) -> None:
    """Raise unless ``target`` is a plain layer file difface can rewrite (call before sampling)."""
    if not target.realPath:
        raise OutputError(f"{target.identifier}: cannot attach to a layer that has no file")
    if target.GetFileFormat().formatId == "usdz" or "[" in target.identifier:
        raise OutputError(f"{target.identifier}: cannot attach into a usdz package; attach the result in a "
                          "layer that sublayers or references the package")
    folder = os.path.dirname(target.realPath)
    if not os.access(target.realPath, os.W_OK) or not os.access(folder, os.W_OK):
        raise OutputError(f"{target.realPath}: not writable, cannot attach the result to it")


def attach_sublayer(target: Sdf.Layer, path: str | os.PathLike) -> bool:
    """Insert ``path`` as the strongest sublayer of ``target`` (rewritten atomically).

    Returns False when it is already attached.
    """
    if is_attached(target, path):
        return False
    check_attachable(target)
    target.subLayerPaths.insert(0, relative_asset_path(target, path))
    try:
        atomic_export(target, target.realPath)
    except BaseException:
        del target.subLayerPaths[0]
        raise
    target.Reload(force=True)     # in memory == on disk again (no dirty state left behind)
    return True


def shadowing_opinions(layers: list[Sdf.Layer], properties: list[str]) -> list[str]:
    """``prim.property`` paths of ``properties`` that one of ``layers`` already authors a value for.

    A result layer inserted below such a layer cannot override those values.
    """
    found = []
    for prop in properties:
        for layer in layers:
            spec = layer.GetPropertyAtPath(prop)
            if spec is not None and (spec.HasDefaultValue() or layer.GetNumTimeSamplesForPath(prop)):
                found.append(f"{prop} in {layer.realPath or layer.identifier}")
                break
    return found
