"""``process_stage``: stage reader -> engine -> result layer. Behind ``difface process``.

The engine (torch) is imported only when a synthesis actually runs, so an unchanged rerun and
every early error stay cheap.
"""
from __future__ import annotations

import hashlib
import json
import os
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from difface_usd import __version__, bound
from difface_usd.characters import folds
from difface_usd.errors import EditError, OutputError, StageError, TopologyError
from difface_usd.limits import check_overrides
from difface_usd.stage.composition import check_after_writing, check_before_sampling
from difface_usd.stage.constraints import face_known, face_on_stage, head_known, head_on_stage, paste
from difface_usd.stage.current import current_orient, current_points
from difface_usd.stage.edits import Edit, PartPlan, plan_part, read_edits
from difface_usd.stage.layers import (attach_sublayer, check_attachable, engine_record, read_provenance,
                                      shadowing_opinions)
from difface_usd.stage.output import (applied_edits, attach_layer, check_output, choose_output, n_vertices, same_file,
                                      stronger_layers, target_prim_objects)
from difface_usd.stage.request import Target, find_targets
from difface_usd.stage.skel import posed_points
from difface_usd.stage.skel_plan import SkelPlan, plan_skel
from difface_usd.stage.stage_io import open_stage
from difface_usd.stage.writer import TargetResult, write_result_layer
from difface_usd.topology import MAX_STRETCH, neighbour_stretch

@dataclass
class Plan:
    """One target with the edits that apply to it."""

    target: Target
    edits: list[Edit]
    face: PartPlan | None = None
    head: PartPlan | None = None
    skel: SkelPlan | None = None          # blendshape output (difface:output), None = points only
    binding: object | None = None     # difface_usd.characters.Binding of a bound character mesh
    head_axes: np.ndarray | None = None   # [3, 3] model axes -> a bound character's head prim (rotation.model_to_head_axes)


@dataclass
class Summary:
    """What ``process_stage`` did; ``as_dict()`` is the ``--json`` output."""

    stage: str
    output: str
    written: bool
    request_hash: str
    prims: list[str]
    frames: dict[str, dict]
    samples: int
    edits: list[str]
    attached_to: str | None = None
    layers_written: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)

    @property
    def attach_hint(self) -> str:
        return (f"attach it with `difface process {self.stage} --attach`, or add "
                f"@{self.output}@ to the subLayers of {self.stage} (or of an edit layer)")

    def as_dict(self) -> dict:
        return {"stage": self.stage, "output": self.output, "written": self.written,
                "unchanged": not self.written, "requestHash": self.request_hash, "prims": self.prims,
                "frames": self.frames, "samples": self.samples, "edits": self.edits,
                "attachedTo": self.attached_to, "layersWritten": self.layers_written, "warnings": self.warnings, "timings": self.timings}


def plan_edits(stage, targets: list[Target], output: str) -> list[Plan]:
    applied = applied_edits(stage, exclude=output)
    plans = []
    for target in targets:
        edits = read_edits(target_prim_objects(stage, target), target.shot, n_vertices(target), applied)
        plan = Plan(target, edits)
        plan.skel = plan_skel(stage, target.face.path, target.face.rest, target.shot.times) \
            if target.face is not None else None
        if edits and target.face is not None:
            mesh = stage.GetPrimAtPath(target.face.path)
            current = current_points(mesh, target.shot)
            if current is None:          # a blendShapes result: what the weights pose is what edits keep
                current = posed_points(mesh, target.shot.times)
            plan.face = plan_part(edits, "face", target.shot, current)
        if edits and target.head is not None:
            plan.head = plan_part(edits, "head", target.shot,
                                  current_orient(stage.GetPrimAtPath(target.head.path), target.shot))
        plans.append(plan)
    return plans


def _sha(*arrays: np.ndarray) -> str:
    h = hashlib.sha256()
    for a in arrays:
        h.update(str(a.shape).encode() + np.ascontiguousarray(a).tobytes())
    return h.hexdigest()


def _part_fingerprint(part: PartPlan | None) -> dict | None:
    if part is None:
        return None
    keys = sorted(part.keys)
    arrays = [part.regenerate] + [part.keys[k] for k in keys]
    if part.current is not None:
        arrays.append(part.current)
    return {"keys": keys, "arrays": _sha(*arrays)}


def request_hash(plans: list[Plan], model_hashes: dict[str, str], model_configs: dict[str, str]) -> str:
    """Hash of everything that determines the result layer; equal hashes mean an unchanged rerun.
    ``model_configs``: per model, the digest of its checkpoints' sampling config (a new audio
    window or default in a model's JSON reruns its shots, as new weights do)."""
    items = []
    for plan in plans:
        t = plan.target
        s = t.settings
        items.append({
            "driver": t.driver, "prims": t.prims,
            "settings": [s.seed, s.samples, s.steps, s.sampler, s.guidance, s.conditioning, s.style],
            "model": model_hashes[s.model or ""], "modelConfig": model_configs[s.model or ""],
            "shot": [t.shot.start, t.shot.n_frames, t.shot.tcps],
            "audio": [t.audio.sha256, t.audio.start, t.audio.media_offset, len(t.audio.samples)] if t.audio else None,
            "face": _sha(t.face.rest, t.face.face_counts, t.face.face_indices) if t.face else None,
            "head": [t.head.pivot.tolist(), t.head.own_ops] if t.head else None,
            "edits": [e.key for e in plan.edits],
            "facePlan": _part_fingerprint(plan.face), "headPlan": _part_fingerprint(plan.head),
            "binding": plan.binding.digest() if plan.binding is not None else None,
        })
        if plan.binding is not None:       # only then: unbound requests keep their earlier hashes
            items[-1]["foldGuard"] = folds.SETTINGS
            if plan.head_axes is not None:
                items[-1]["headAxes"] = np.round(plan.head_axes, 9).tolist()
        if plan.skel is not None:          # only then: points-only requests keep their earlier hashes
            items[-1]["skel"] = plan.skel.fingerprint()
    from difface_usd.assets.healing import healed_blinks_digest

    blob = json.dumps({"tool": __version__, "blinkHealing": healed_blinks_digest(), "targets": items},
                      sort_keys=True, default=float)
    return hashlib.sha256(blob.encode()).hexdigest()


def check_topology(target: Target, face_model) -> None:
    """The mesh must have the model's vertex count, its vertex order and a valid face list."""
    face = target.face
    if face is None or face_model is None:
        return
    expected = int(face_model.template.shape[0])
    if len(face.rest) != expected:
        raise TopologyError(f"{face.path}: mesh has {len(face.rest)} points, the face model "
                            f"{face_model.path} expects {expected}")
    stretch = neighbour_stretch(face_model.template, face.rest)
    if stretch > MAX_STRETCH:
        raise TopologyError(f"{face.path}: mesh has the {expected} points of the face model {face_model.path} "
                            f"but not its vertex order (the template's neighbouring vertices lie {stretch:.0f}x "
                            f"farther apart on it); re-export it without reordering points")
    if face.face_indices.size and (face.face_indices.min() < 0 or face.face_indices.max() >= expected):
        raise TopologyError(f"{face.path}: faceVertexIndices reach outside the {expected} points")
    if int(face.face_counts.sum()) != face.face_indices.size:
        raise TopologyError(f"{face.path}: faceVertexCounts sum to {int(face.face_counts.sum())} but there are "
                            f"{face.face_indices.size} faceVertexIndices")


def _engine_edits(plan: Plan, fps: float, n_model: int):
    from difface_usd.engine.api import Edits

    t = plan.target
    edits = Edits()
    if plan.face is not None:
        values, edits.face_mask = face_known(plan.face, t.shot, fps, n_model, t.face.rest)
        edits.face_values = bound.to_engine(plan, values)
    if plan.head is not None:
        values, edits.head_mask = head_known(plan.head, t.shot, fps, n_model)
        edits.head_values = bound.head_to_engine(plan, values)
    return edits


def synthesize_target(plan: Plan, models, progress=None, synthesizer=None) -> tuple[TargetResult, dict]:
    """``synthesizer``: a stand-in for ``engine.api.synthesize`` (the batch runner's, which batches lines)."""
    from difface_usd.engine.api import synthesize

    synthesize = synthesizer or synthesize
    t = plan.target
    fps = next(m.fps for m in (models.face, models.head) if m is not None)
    n_model = t.shot.model_frames(fps) if t.audio is None else int(round(t.audio.duration * fps))
    synthesis = synthesize(
        (t.audio.samples, t.audio.sample_rate) if t.audio else None,
        model=models, seed=t.settings.seed, samples=t.settings.samples, steps=t.settings.steps,
        sampler=t.settings.sampler, guidance=t.settings.guidance,
        edits=_engine_edits(plan, fps, n_model) if plan.edits else None,
        frames=n_model if t.audio is None else None,
        template=None if plan.skel and plan.skel.retarget else bound.engine_template(plan), parts=t.parts,
        progress=progress,
        style=t.settings.style or None)
    result = TargetResult(t.shot)
    if t.face is not None:
        result.face_path = t.face.path
        face = synthesis.face if plan.skel and plan.skel.retarget else bound.from_engine(plan, synthesis.face)
        on_stage = bound.blend_keys(face_on_stage(face, synthesis.fps, t.shot), plan, t.shot.tcps)
        if not (plan.skel and plan.skel.retarget):          # ARKit-driven points are the rig's own
            on_stage, result.fold_guard = bound.guard_folds(on_stage, plan, t.shot)
        result.points = paste(on_stage, plan.face)
    if t.head is not None:
        result.head_path, result.pivot, result.head_ops = t.head.path, t.head.pivot, t.head.own_ops
        head = bound.head_to_stage(plan, synthesis.head)      # a bound character turns about its own axes
        result.orient = paste(head_on_stage(head, synthesis.fps, t.shot), plan.head)
    if plan.skel is not None:
        result.skel = plan.skel.result(result.points, str(result.host), plan.face)
        if plan.skel.replaces_points:
            result.points = None       # a point cache would hide the blendshape animation in DCCs
    return result, synthesis.provenance


def written_properties(plans: list[Plan]) -> list[str]:
    props = []
    for plan in plans:
        if plan.target.face is not None and (plan.skel is None or not plan.skel.replaces_points):
            props += [f"{plan.target.face.path}.points", f"{plan.target.face.path}.extent"]
        if plan.skel is not None:
            props += plan.skel.written_properties()
        if plan.target.head is not None:
            props += [f"{plan.target.head.path}.xformOpOrder"]
    return props


def read_plans(stage, prims: list[str] | None, output: str | None, overrides: dict,
               output_roots: list[str] | tuple[str, ...] = ()) -> tuple[list[Plan], str]:
    """The targets and their edits, read with the output layer muted, and the output path."""
    targets = find_targets(stage, prims, **overrides)
    out = choose_output(stage, targets, output, output_roots)
    check_output(stage, out)
    used = [layer for layer in stage.GetUsedLayers() if same_file(layer, out)]
    if used:
        # Read the stage as it is without this result: the rerun and the edits see the same inputs.
        stage.MuteLayer(used[0].identifier)
        targets = find_targets(stage, prims, **overrides)
    plans = plan_edits(stage, targets, out)
    bound.attach_bindings(stage, plans)
    return plans, out


def load_checked_models(plans: list[Plan]) -> tuple[dict, dict[str, str]]:
    """Each distinct model once (keyed by its path, "" = shipped), topology checked; and their hashes."""
    from difface_usd.engine.api import load_models

    loaded = {}
    for plan in plans:
        key = plan.target.settings.model or ""
        if key not in loaded:
            loaded[key] = load_models(plan.target.settings.model)
        face_model = loaded[key].face if plan.target.face else None
        if plan.skel is not None:
            plan.skel.retarget = plan.skel.needs_retarget(face_model)
            if plan.skel.retarget and plan.face is not None:
                raise EditError(f"{plan.target.face.path}: face edits on a character driven through ARKit weights "
                                "are not supported; edit the weights in the DCC")
        if plan.binding is not None:
            bound.check_bound(plan, face_model)
        elif plan.skel is None or not plan.skel.retarget:
            check_topology(plan.target, face_model)
    hashes = {k: "+".join(m.sha256 for m in (v.face, v.head) if m is not None) for k, v in loaded.items()}
    return loaded, hashes


def model_config_digests(loaded: dict) -> dict[str, str]:
    """Per model of ``load_checked_models``, the digest of its parts' ``sampling_config``."""
    return {k: hashlib.sha256(json.dumps([m.sampling_config for m in (v.face, v.head) if m is not None],
                                         sort_keys=True).encode()).hexdigest() for k, v in loaded.items()}


def layer_provenance(stage, plans: list[Plan], request: str, model_hashes: dict, engine: dict, *,
                     model_configs: dict) -> dict:
    """customLayerData["difface"] of a result: the first target's settings, every target's engine record.

    sampler / steps / guidance are the values the engine actually used for the first target (its
    face part, else its head), not the authored "model default" sentinels.
    """
    first = plans[0].target.settings
    model_names = {p.target.driver: p.target.settings.model_name for p in plans}
    parts = engine[plans[0].target.driver]["engine"]["parts"]
    used = parts.get("face") or parts["head"]
    return {
        "toolVersion": __version__, "requestHash": request, "modelHash": model_hashes[first.model or ""],
        "modelConfigHash": model_configs[first.model or ""],      # the JSON that decides results (a fitted head spread)
        "seed": first.seed, "samples": first.samples, "sampler": used["sampler"],
        "steps": int(used["steps"]), "guidance": float(used["guidance"]),
        "audioHash": plans[0].target.audio.sha256 if plans[0].target.audio else "",
        "stage": os.path.basename(stage.GetRootLayer().realPath),
        "appliedEdits": [e.key for p in plans for e in p.edits],
        "targets": {driver: _portable(record, model_names[driver]) for driver, record in engine.items()},
    }


def _portable(record: dict, model_name: str) -> dict:
    """An engine record without the absolute model paths it carries: the same shot on another
    farm node or checkout gives the same bytes (the model is identified by its hash)."""
    parts = {part: {**prov, "model": model_name} for part, prov in record["engine"]["parts"].items()}
    return {**record, "engine": {**record["engine"], "parts": parts}}


def check_placement(stage, plans: list[Plan], out: str, target_layer, attach: bool) -> list[str]:
    """Before sampling: the result can be attached where asked and will show on the composed stage.

    Raises when attaching; returns warnings otherwise (``--output`` a TD attaches elsewhere).
    """
    if attach:
        check_attachable(target_layer)
    shadowed = shadowing_opinions(stronger_layers(stage, target_layer), written_properties(plans))
    if shadowed and attach:
        raise StageError(f"{shadowed[0]}: authored above where the result would be attached, so the result "
                         "could not override it; author the mesh/head in a referenced asset or a sublayer")
    warnings = [f"{s}: the result cannot override it from a sublayer" for s in shadowed]
    covered = {s.split(" in ")[0] for s in shadowed}
    return warnings + [w for w in check_before_sampling(stage, [p.target for p in plans], output=out,
                                                        attach_layer=target_layer, attach=attach)
                       if w.split(": ")[0] not in covered]


def synthesize_all(plans: list[Plan], loaded: dict, progress=None, synthesizer=None) -> tuple[list[TargetResult], dict]:
    results, engine = [], {}
    for plan in plans:
        driver = plan.target.driver
        report = (lambda done, total, prim=driver: progress(prim, done, total)) if progress else None
        result, engine_prov = synthesize_target(plan, loaded[plan.target.settings.model or ""], report, synthesizer)
        results.append(result)
        engine[driver] = {"prims": plan.target.prims, "engine": engine_record(engine_prov)}
        if plan.binding is not None:
            engine[driver]["binding"] = {"digest": plan.binding.digest(), "foldGuard": result.fold_guard}
        if result.skel is not None:
            engine[driver]["blendShapes"] = result.skel.provenance
    return results, engine


def process_stage(stage_path: str | os.PathLike, *, prims: list[str] | None = None, output: str | None = None,
                  model: str | None = None, samples: int | None = None, seed: int | None = None,
                  steps: int | None = None, sampler: str | None = None, guidance: float | None = None,
                  attach: bool = False, attach_to: str | None = None, force: bool = False,
                  output_roots: list[str] | tuple[str, ...] = (),
                  progress: Callable[[str, int, int], None] | None = None, synthesizer=None) -> Summary:
    """Synthesize every (or the chosen) difface prim of a stage into one result layer.

    Flags override the authored values for this run only. ``progress(prim, done, total)`` reports
    denoising steps. The stage's own layers are never written, except the root (or ``attach_to``)
    layer when attaching. An authored ``difface:outputLayer`` must lie in the shot's folder, in
    ``DIFFACE_OUTPUT_ROOTS`` or in ``output_roots``. Every check runs before the first sampling step.
    """
    timings = {}
    clock = time.perf_counter()
    overrides = dict(model=model and os.path.abspath(model), samples=samples, seed=seed, steps=steps,
                     sampler=sampler, guidance=guidance, model_name=model and os.path.basename(os.path.normpath(model)))
    check_overrides(**overrides)
    stage = open_stage(stage_path)
    plans, out = read_plans(stage, prims, output, overrides, output_roots)
    timings["read"] = time.perf_counter() - clock

    clock = time.perf_counter()
    loaded, model_hashes = load_checked_models(plans)
    model_configs = model_config_digests(loaded)
    request = request_hash(plans, model_hashes, model_configs)
    timings["load"] = time.perf_counter() - clock

    will_attach = attach or attach_to is not None
    target_layer = attach_layer(stage, attach_to)
    warnings = check_placement(stage, plans, out, target_layer, will_attach)

    previous = read_provenance(out)
    dropped = sorted(set((previous or {}).get("targets", {})) - {p.target.driver for p in plans})
    if dropped:
        raise OutputError(f"{out}: also holds the result of {', '.join(dropped)}, which this run would drop; "
                          "give --output for a separate layer")
    written = force or previous is None or previous.get("requestHash") != request
    if written:
        clock = time.perf_counter()
        results, engine = synthesize_all(plans, loaded, progress, synthesizer)
        timings["synthesize"] = time.perf_counter() - clock
        clock = time.perf_counter()
        write_result_layer(out, results, stage.GetTimeCodesPerSecond(),
                           layer_provenance(stage, plans, request, model_hashes, engine, model_configs=model_configs))
        timings["write"] = time.perf_counter() - clock

    layers_written = [out] if written else []
    if will_attach and attach_sublayer(target_layer, out):
        layers_written.append(target_layer.realPath)
    if written:
        warnings += [w for w in check_after_writing(stage, results, output=out, attach_layer=target_layer,
                                                    attach=will_attach) if w not in warnings]
    shots = {p.target.driver: p.target.shot for p in plans}
    return Summary(
        stage=stage.GetRootLayer().realPath, output=out, written=written, request_hash=request,
        prims=[p for plan in plans for p in plan.target.prims],
        frames={d: {"start": s.start, "end": s.end, "count": s.n_frames, "timeCodesPerSecond": s.tcps}
                for d, s in shots.items()},
        samples=max(p.target.settings.samples for p in plans),
        edits=[f"{e.prim}:{e.name}" for p in plans for e in p.edits],
        attached_to=target_layer.realPath if will_attach else None, layers_written=layers_written,
        warnings=warnings, timings={k: round(v, 4) for k, v in timings.items()})
