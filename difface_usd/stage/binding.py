"""A character binding in USD: the DiffaceBindingAPI overlay layer ``difface bind`` writes, and
``read_binding`` that turns it back into a ``difface_usd.characters.Binding``.

The overlay holds ``over`` specs only and sublayers nothing: the asset itself is never written.
A shot composes it by sublayering it (same prim paths) or by referencing it in place of the
asset: the overlay then sublayers the asset (``wrap=True``) so it stands for the bound asset.
"""
from __future__ import annotations

import functools
import os
from dataclasses import replace
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, Vt

from difface_usd.characters.alignment import Similarity
from difface_usd.characters.binding import Binding
from difface_usd.characters.blinks import BlinkRepair
from difface_usd.characters.creases import CreaseBlend
from difface_usd.characters.mesh import CharacterMesh, mesh_hash
from difface_usd.characters.template import default_template
from difface_usd.errors import BindingError, StageError
from difface_usd.stage import names
from difface_usd.stage.layers import atomic_export, relative_asset_path
from difface_usd.topology import same_order

V = Sdf.ValueTypeNames
# attribute suffix -> (value type, Binding field); arrays as they are stored
ARRAYS = {
    "fitted": (V.Point3fArray, "fitted", np.float32), "triangles": (V.IntArray, "triangles", np.int32),
    "barycentrics": (V.Float2Array, "barycentrics", np.float32), "offsets": (V.FloatArray, "offsets", np.float32),
    "weights": (V.FloatArray, "weights", np.float32), "inverseVertices": (V.Int3Array, "inverse_vertices", np.int32),
    "inverseWeights": (V.Float3Array, "inverse_weights", np.float32),
}


def attr_name(suffix: str) -> str:
    return f"{names.BINDING_PREFIX}:{suffix}"


def character_mesh(prim: Usd.Prim) -> CharacterMesh:
    """The mesh's untimed points and faces, checked (BindingError names the prim)."""
    if not prim or not prim.IsA(UsdGeom.Mesh):
        raise StageError(f"{prim.GetPath() if prim else '?'}: not a Mesh prim")
    mesh = UsdGeom.Mesh(prim)
    points = mesh.GetPointsAttr().Get(Usd.TimeCode.Default())
    counts = mesh.GetFaceVertexCountsAttr().Get()
    indices = mesh.GetFaceVertexIndicesAttr().Get()
    return CharacterMesh.from_polygons(str(prim.GetPath()), np.asarray(points if points is not None else []),
                                       np.asarray(counts if counts is not None else [], np.int64),
                                       np.asarray(indices if indices is not None else [], np.int64))


def _set(prim: Usd.Prim, suffix: str, type_name, value) -> None:
    prim.CreateAttribute(attr_name(suffix), type_name, custom=False, variability=Sdf.VariabilityUniform).Set(value)


def _regions(binding: Binding) -> tuple[list[str], list[int], np.ndarray]:
    keys = sorted(binding.regions)
    ids = [np.asarray(binding.regions[k], np.int32) for k in keys]
    return keys, [len(i) for i in ids], np.concatenate(ids) if ids else np.zeros(0, np.int32)


def author_binding(prim: Usd.Prim, binding: Binding) -> None:
    """Apply DiffaceBindingAPI to ``prim`` and author every binding attribute (current edit target)."""
    prim.ApplyAPI(names.BINDING_API)
    _set(prim, "vertexCount", V.Int, binding.vertex_count)
    _set(prim, "meshHash", V.String, binding.mesh_hash)
    _set(prim, "templateHash", V.String, binding.template_hash)
    _set(prim, "transform", V.Matrix4d, Gf.Matrix4d(binding.similarity.matrix().tolist()))
    _set(prim, "pivot", V.Point3f, Gf.Vec3f(*(float(x) for x in binding.pivot)))
    for suffix, (type_name, field, dtype) in ARRAYS.items():
        value = np.ascontiguousarray(getattr(binding, field), dtype=dtype)
        _set(prim, suffix, type_name, type_name.type.pythonClass.FromNumpy(value))
    keys, counts, ids = _regions(binding)
    _set(prim, "regionNames", V.TokenArray, Vt.TokenArray(keys))
    _set(prim, "regionCounts", V.IntArray, Vt.IntArray(counts))
    _set(prim, "regionIndices", V.IntArray, Vt.IntArray.FromNumpy(ids))
    _set(prim, "residualNames", V.TokenArray, Vt.TokenArray(list(binding.residuals_mm)))
    _set(prim, "residuals", V.FloatArray, Vt.FloatArray([float(v) for v in binding.residuals_mm.values()]))
    repair = binding.blink_repair or BlinkRepair.empty()
    _set(prim, "blinkRepairKnots", V.FloatArray, Vt.FloatArray.FromNumpy(repair.knots.astype(np.float32)))
    _set(prim, "blinkRepairVertices", V.IntArray, Vt.IntArray.FromNumpy(repair.vertices.astype(np.int32)))
    _set(prim, "blinkRepairChanges", V.Vector3fArray,
         Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(repair.changes, np.float32).reshape(-1, 3)))
    blend = binding.crease_blend
    _set(prim, "creaseBlendVertices", V.IntArray,
         Vt.IntArray.FromNumpy(np.zeros(0, np.int32) if blend is None else blend.vertices.astype(np.int32)))
    _set(prim, "creaseBlendWeights", V.FloatArray,
         Vt.FloatArray.FromNumpy(np.zeros(0, np.float32) if blend is None else blend.weights.astype(np.float32)))
    _set(prim, "creaseBlendStrength", V.Float, 0.0 if blend is None else float(blend.strength))


def _blink_repair(prim: Usd.Prim, n_vertices: int) -> BlinkRepair | None:
    """The stored blink repair, checked; None for a binding written before it existed."""
    if _value(prim, "blinkRepairVertices") is None:
        return None
    knots = _array(prim, "blinkRepairKnots").astype(np.float64)
    vertices = _array(prim, "blinkRepairVertices").astype(np.int64)
    changes = _array(prim, "blinkRepairChanges").astype(np.float64)
    empty = BlinkRepair.empty()
    shape = (empty.changes.shape[0], len(knots) - 1, len(vertices), 3)
    if (len(knots) < 2 or knots[0] != 0 or not (np.diff(knots) > 0).all() or changes.size != int(np.prod(shape))
            or (len(vertices) and not (0 <= vertices.min() and vertices.max() < n_vertices))
            or not np.isfinite(changes).all()):
        raise BindingError(f"{prim.GetPath()}: its {attr_name('blinkRepair')}* attributes are inconsistent "
                           f"(knots, vertex ids in 0..{n_vertices - 1}, {shape} finite changes); run difface bind again")
    return BlinkRepair(vertices, changes.reshape(shape), knots)


def _crease_blend(prim: Usd.Prim, mesh: CharacterMesh, binding: Binding) -> CreaseBlend | None:
    """The stored crease blend of ``binding``'s mesh, checked; None where there is none (or the
    binding was written before it existed)."""
    if _value(prim, "creaseBlendVertices") is None:
        return None
    vertices = _array(prim, "creaseBlendVertices").astype(np.int64)
    weights = _array(prim, "creaseBlendWeights").astype(np.float64)
    strength = _value(prim, "creaseBlendStrength")
    if len(vertices) == 0 and len(weights) == 0:
        return None
    if (len(vertices) != len(weights) or not (0 <= vertices.min() and vertices.max() < mesh.n_vertices)
            or (np.diff(vertices) <= 0).any() or not (np.isfinite(weights).all() and (weights > 0).all()
                                                     and (weights <= 1).all())
            or strength is None or not (np.isfinite(strength) and strength > 0)):
        raise BindingError(f"{prim.GetPath()}: its {attr_name('creaseBlend')}* attributes are inconsistent "
                           f"(ascending vertex ids in 0..{mesh.n_vertices - 1}, one weight in (0, 1] each, a "
                           "positive strength); run difface bind again")
    return CreaseBlend.for_binding(binding, mesh.triangles, vertices=vertices, weights=weights, strength=float(strength))


def default_binding_path(asset: str | os.PathLike) -> Path:
    asset = Path(asset).absolute()
    return asset.with_name(f"{asset.stem}.binding.usda")


def write_binding_layer(asset: str | os.PathLike, prim_path: str, binding: Binding, out: str | os.PathLike,
                        *, wrap: bool = True) -> Path:
    """Write the overlay ``out`` (atomically) with ``binding`` on ``prim_path``; the asset is untouched.

    ``wrap``: the overlay sublayers the asset, so referencing it gives the bound asset.
    """
    asset, out = Path(asset).absolute(), Path(out).absolute()
    if out.resolve() == asset.resolve():
        raise StageError(f"{out}: is the asset itself; the binding goes into an overlay layer beside it")
    source = Sdf.Layer.FindOrOpen(str(asset))
    layer = Sdf.Layer.CreateAnonymous(out.suffix.lstrip("."))
    for key in ("upAxis", "metersPerUnit"):
        if source.pseudoRoot.HasInfo(key):
            layer.pseudoRoot.SetInfo(key, source.pseudoRoot.GetInfo(key))
    if source.HasDefaultPrim():
        layer.defaultPrim = source.defaultPrim
    repaired = len(binding.blink_repair.vertices) if binding.blink_repair else 0
    blended = len(binding.crease_blend.vertices) if binding.crease_blend else 0
    layer.customLayerData = {"difface": {"binding": str(prim_path), "vertexCount": binding.vertex_count,
                                         "meshHash": binding.mesh_hash, "residualsMm": binding.residuals_mm,
                                         "blinkRepairVertices": repaired, "creaseBlendVertices": blended}}
    stage = Usd.Stage.Open(layer)
    author_binding(stage.OverridePrim(prim_path), binding)
    del stage            # sublayer the asset only now: composing it from an anonymous layer cannot resolve it
    if wrap:
        layer.subLayerPaths.append(relative_asset_path(layer, asset, base=out.parent))
    atomic_export(layer, out)
    return out


@functools.cache
def _schema_type(suffix: str) -> Sdf.ValueTypeName:
    """The type ``usd_schemas/schema.usda`` gives ``difface:binding:<suffix>``."""
    definition = Usd.SchemaRegistry().FindAppliedAPIPrimDefinition(names.BINDING_API)
    return definition.GetSchemaAttributeSpec(attr_name(suffix)).typeName


def _value(prim: Usd.Prim, suffix: str):
    """The binding attribute's value (None where it is not authored), refused when its strongest
    opinion is not of the schema's type (a hand-edited or foreign overlay: ``GetTypeName`` reports
    the schema's type whatever is authored, ``Get`` returns what is)."""
    attr = prim.GetAttribute(attr_name(suffix))
    value = attr.Get()
    authored = next(iter(attr.GetPropertyStack()), None)
    if value is not None and authored is not None and authored.typeName != _schema_type(suffix):
        raise BindingError(f"{prim.GetPath()}: {attr_name(suffix)} is authored as {authored.typeName}, the schema's "
                           f"type is {_schema_type(suffix)}; run difface bind again")
    return value


def _array(prim: Usd.Prim, suffix: str) -> np.ndarray:
    value = _value(prim, suffix)
    if value is None:
        raise BindingError(f"{prim.GetPath()}: {names.BINDING_API} lacks {attr_name(suffix)}; run difface bind again")
    return np.asarray(value)


def _check_belongs(prim: Usd.Prim, mesh: CharacterMesh, count: int, digest: str) -> None:
    if count != mesh.n_vertices:
        raise BindingError(f"{prim.GetPath()}: its binding was made for a mesh of {count} points, this mesh has "
                           f"{mesh.n_vertices}; run difface bind on this mesh again")
    if digest != mesh.hash:
        raise BindingError(f"{prim.GetPath()}: its binding was made for another mesh (meshHash {digest[:12]}, this "
                           f"mesh {mesh.hash[:12]}: points or faces changed); run difface bind on this mesh again")


def read_binding(prim: Usd.Prim) -> Binding | None:
    """The prim's binding (None without DiffaceBindingAPI); BindingError when it does not belong to
    this mesh (point count or hash) or to the shipped template, or is incomplete."""
    if not prim.HasAPI(names.BINDING_API):
        return None
    mesh = character_mesh(prim)
    get = functools.partial(_value, prim)
    _check_belongs(prim, mesh, int(get("vertexCount")), str(get("meshHash")))
    template = default_template()
    if str(get("templateHash")) != template.hash:
        raise BindingError(f"{prim.GetPath()}: its binding was fitted to another template "
                           f"({str(get('templateHash'))[:12]}); run difface bind again")
    arrays = {field: _array(prim, suffix).astype(np.int64 if dtype == np.int32 else np.float64)
              for suffix, (_, field, dtype) in ARRAYS.items()}
    if len(arrays["triangles"]) != mesh.n_vertices or len(arrays["fitted"]) != template.n_vertices:
        raise BindingError(f"{prim.GetPath()}: its binding arrays do not match the mesh and template sizes")
    counts = _array(prim, "regionCounts").astype(np.int64)
    ids = np.split(_array(prim, "regionIndices").astype(np.int64), np.cumsum(counts)[:-1])
    regions = dict(zip([str(n) for n in get("regionNames")], ids)) if len(counts) else {}
    residuals = dict(zip([str(n) for n in get("residualNames") or []], [float(v) for v in get("residuals") or []]))
    binding = Binding(template_points=template.points, template_faces=template.faces,
                      similarity=Similarity.from_matrix(np.array(get("transform"))), rest=mesh.points,
                      mesh_hash=mesh.hash, template_hash=template.hash, pivot=np.asarray(get("pivot"), np.float64),
                      regions=regions, residuals_mm=residuals, blink_repair=_blink_repair(prim, mesh.n_vertices),
                      **arrays)
    blend = _crease_blend(prim, mesh, binding)
    return binding if blend is None else replace(binding, crease_blend=blend)


def mesh_regions(prim: Usd.Prim) -> dict[str, np.ndarray]:
    """Named vertex ids (lips, jaw, eyelids, face, eyes, lip midlines, ...) of a face mesh: a bound
    mesh's regions derived through its binding, the default head's own for a mesh in its vertex
    count and order (``topology.same_order``), else none. Masks, previews and metrics look regions
    up here, never by count alone."""
    binding = read_binding(prim)
    if binding is not None:
        return dict(binding.regions)
    from difface_usd.assets import default_head

    head = default_head()
    points = UsdGeom.Mesh(prim).GetPointsAttr().Get()
    if points is not None and same_order(head.points, np.asarray(points, np.float32)):
        return {name: np.asarray(ids, np.int64) for name, ids in head.regions.items()}
    return {}


__all__ = ["author_binding", "character_mesh", "default_binding_path", "mesh_hash", "mesh_regions",
           "read_binding", "write_binding_layer"]


def read_landmarks(path: str | os.PathLike) -> dict[str, int]:
    """``{"nose_tip": 123, ...}`` from a JSON file; BindingError naming the file when malformed."""
    import json

    try:
        data = json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise BindingError(f"{path}: cannot read landmarks ({exc})") from None
    if not isinstance(data, dict) or not all(isinstance(k, str) for k in data):
        raise BindingError(f"{path}: landmarks must be a JSON object of name -> vertex id")
    for key, value in data.items():
        if not isinstance(value, int) or isinstance(value, bool):
            raise BindingError(f"{path}: landmark {key!r} must be an integer vertex id, got {value!r}")
    return data


def torn_points_of(asset: str | os.PathLike, prim_path: str, binding: Binding) -> np.ndarray:
    """``characters.binding.torn_points`` of the mesh ``prim_path`` of ``asset`` (for ``difface bind``'s report)."""
    from difface_usd.characters.binding import torn_points
    from difface_usd.stage.stage_io import open_stage

    stage = open_stage(asset)          # held: a prim of a stage that is gone is invalid
    return torn_points(binding, character_mesh(stage.GetPrimAtPath(prim_path)).triangles)


def bind_prim(asset: str | os.PathLike, prim_path: str, *, landmarks: dict[str, int] | None = None,
              out: str | os.PathLike | None = None) -> tuple[Binding, Path]:
    """Bind the mesh ``prim_path`` of ``asset`` and write the overlay (default ASSET.binding.usda)."""
    from difface_usd.characters.binding import bind
    from difface_usd.stage.stage_io import open_stage

    out = Path(out).absolute() if out else default_binding_path(asset)
    if out.suffix not in (".usda", ".usdc", ".usd"):
        raise StageError(f"{out}: the binding layer must be a .usda, .usdc or .usd file")
    if not out.parent.is_dir():
        raise StageError(f"{out}: folder {out.parent} does not exist")
    stage = open_stage(asset)
    prim = stage.GetPrimAtPath(prim_path)
    if not prim:
        raise StageError(f"{prim_path}: no such prim on {asset}")
    binding = bind(character_mesh(prim), landmarks=landmarks)
    return binding, write_binding_layer(asset, prim_path, binding, out)
