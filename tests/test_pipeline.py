"""process_stage end to end on real stages with a tiny model trained by our own training code."""
import os

import numpy as np
import pytest
from pxr import Gf, Sdf, Usd, UsdGeom

from difface_usd.errors import AudioError, EditError, OutputError, StageError, TopologyError
from difface_usd.pipeline import process_stage
from helpers_usd import add_edit_layer, composed_points, digest_files, refused_writing_nothing, tiny_shot, write_wav


def assert_camel_case_with_one_audio_hash(record) -> None:
    """Every key of a result layer's provenance is camelCase, and the audio hash is stored once."""
    keys, stack = [], [record]
    while stack:
        node = stack.pop()
        for key, value in dict(node).items():
            keys.append(key)
            if hasattr(value, "items"):
                stack.append(value)
    targets = set(dict(record["targets"]))
    assert not [k for k in keys if "_" in k and k not in targets], keys
    assert sum("audio" in k.lower() and ("hash" in k.lower() or "sha" in k.lower()) for k in keys) == 1, keys


def _process(shot, model, **kw):
    return process_stage(shot, model=str(model), **kw)


@pytest.mark.parametrize("tcps,start,offset", [(24.0, 1001.0, 0.25), (30.0, 1.0, 0.0), (60.0, 1.0, 0.0)])
def test_result_lands_on_stage_frames_and_covers_audio(tmp_path, tiny_model, tcps, start, offset):
    shot = tiny_shot(tmp_path, tcps=tcps, start=start, media_offset=offset, seconds=2.0)
    before = digest_files(tmp_path)
    summary = _process(shot, tiny_model)
    assert digest_files(tmp_path) == {**before, "shot.difface.usdc": digest_files(tmp_path)["shot.difface.usdc"]}
    n = round((2.0 - offset) * tcps)
    result = Sdf.Layer.FindOrOpen(summary.output)
    assert (result.timeCodesPerSecond, result.framesPerSecond) == (tcps, tcps)
    assert (result.startTimeCode, result.endTimeCode) == (start, start + n - 1)

    stage = Usd.Stage.Open(str(shot))
    stage.GetRootLayer().subLayerPaths.insert(0, summary.output)      # in memory: sources stay untouched
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Shot/Head/Face"))
    np.testing.assert_array_equal(mesh.GetPointsAttr().GetTimeSamples(), start + np.arange(n))
    head = UsdGeom.Xformable(stage.GetPrimAtPath("/Shot/Head"))
    assert [op.GetOpName() for op in head.GetOrderedXformOps()] == [
        "xformOp:translate:diffacePivot", "xformOp:orient:difface", "!invert!xformOp:translate:diffacePivot"]
    assert len(head.GetPrim().GetAttribute("xformOp:orient:difface").GetTimeSamples()) == n
    # Bounds follow the animation: BBoxCache reads the per-frame extent, equal to the points' bounds.
    for t in (start, start + n // 2, start + n - 1):
        pts = np.asarray(mesh.GetPointsAttr().Get(t))
        box = UsdGeom.BBoxCache(t, ["default"], useExtentsHint=False).ComputeUntransformedBound(mesh.GetPrim())
        np.testing.assert_allclose(box.GetRange().GetMin(), pts.min(0), atol=1e-7)
        np.testing.assert_allclose(box.GetRange().GetMax(), pts.max(0), atol=1e-7)
    prov = dict(result.customLayerData["difface"])
    for key in ("toolVersion", "modelHash", "modelConfigHash", "seed", "sampler", "steps", "guidance", "audioHash",
                "requestHash"):
        assert key in prov
    assert_camel_case_with_one_audio_hash(prov)
    assert summary.attach_hint and summary.attached_to is None


def test_layer_offset_of_referenced_shot(tmp_path, tiny_model):
    """The shot (audio and all) is referenced into a sequence at +1000 frames."""
    tiny_shot(tmp_path / "shot", tcps=24, start=1, seconds=1.0)
    seq = Usd.Stage.CreateNew(str(tmp_path / "seq.usda"))
    seq.SetTimeCodesPerSecond(24)
    seq.DefinePrim("/Shot").GetReferences().AddReference(
        Sdf.Reference("./shot/shot.usda", layerOffset=Sdf.LayerOffset(1000)))
    seq.Save()
    summary = _process(tmp_path / "seq.usda", tiny_model, attach=True)
    assert summary.frames["/Shot/Head/Face"]["start"] == 1001
    times, _ = composed_points(tmp_path / "seq.usda")
    np.testing.assert_array_equal(times, 1001 + np.arange(24))


def test_rerun_is_noop_and_force_rewrites(tmp_path, tiny_model):
    shot = tiny_shot(tmp_path)
    first = _process(shot, tiny_model, attach=True)
    after_first = digest_files(tmp_path)
    again = _process(shot, tiny_model, attach=True)
    assert first.written and not again.written and again.request_hash == first.request_hash
    assert digest_files(tmp_path) == after_first
    forced = _process(shot, tiny_model, force=True)
    assert forced.written and digest_files(tmp_path) == after_first      # same seed: bit-identical bytes
    changed = _process(shot, tiny_model, seed=5)
    assert changed.written and changed.request_hash != first.request_hash


def test_a_new_default_in_the_models_json_reruns_the_shot(tmp_path, tiny_model):
    """The weights' hash alone would call the shot unchanged: the checkpoint JSON's sampling
    defaults, audio encoder settings (the shipped Whisper window) and normalisation (a head
    personalised by its spread) are in the request hash too."""
    import json
    import shutil

    from difface_usd.engine.api import load_models

    model = tmp_path / "model"
    shutil.copytree(tiny_model, model)
    shot = tiny_shot(tmp_path / "shot")
    first = _process(shot, model)
    assert not _process(shot, model).written
    face = model / "face.json"
    config = json.loads(face.read_text())
    config["defaults"]["guidance"] = 0.25
    face.write_text(json.dumps(config))
    changed = _process(shot, model)
    assert changed.written and changed.request_hash != first.request_hash
    head = model / "head.json"                 # a head personalised by its spread changes only its normalisation
    config = json.loads(head.read_text())
    config["normalisation"]["std"] = [2 * v for v in config["normalisation"]["std"]]
    head.write_text(json.dumps(config))
    spread = _process(shot, model)
    assert spread.written and spread.request_hash != changed.request_hash
    shipped = load_models().face.sampling_config
    assert shipped["audio_encoder"]["config"]["window_s"] == 8.0 and shipped["defaults"]["guidance"] == 0.8


def test_three_samples_give_three_differing_variants(tmp_path, tiny_model):
    shot = tiny_shot(tmp_path)
    summary = _process(shot, tiny_model, samples=3, attach=True)
    stage = Usd.Stage.Open(str(shot))
    vset = stage.GetPrimAtPath("/Shot/Head").GetVariantSet("diffaceSample")
    assert vset.GetVariantNames() == ["sample0", "sample1", "sample2"] and vset.GetVariantSelection() == "sample0"
    takes = []
    for name in vset.GetVariantNames():
        vset.SetVariantSelection(name)    # session-free: the in-memory root layer is never saved
        attr = stage.GetPrimAtPath("/Shot/Head").GetAttribute("xformOp:orient:difface")
        takes.append(np.array([list(Gf.Quatd(attr.Get(t)).GetImaginary()) for t in attr.GetTimeSamples()]))
    assert summary.samples == 3
    for i in range(3):
        for j in range(i + 1, 3):
            assert not np.array_equal(takes[i], takes[j])


def _edit_layer(folder, name, shot_path, frame, ranges, offset):
    """An edit layer keyframing the mouth at ``frame``: current pose shifted by ``offset`` m."""
    stage = Usd.Stage.Open(str(shot_path))
    current = np.asarray(stage.GetPrimAtPath("/Shot/Head/Face").GetAttribute("points").Get(frame))
    key = (current + np.float32(offset)).astype(np.float32)
    assert folder == shot_path.parent                  # the edit layer lies beside the shot
    add_edit_layer(shot_path, "/Shot/Head/Face", name, ranges, keys={frame: key}, tcps=stage.GetTimeCodesPerSecond())
    return key


def test_keyframe_edits_in_edit_layers_compose(tmp_path, tiny_model):
    shot = tiny_shot(tmp_path, tcps=24, start=1001, seconds=2.0)
    _process(shot, tiny_model, attach=True)
    _, base = composed_points(shot)

    key = _edit_layer(tmp_path, "fix", shot, 1010, [(1005, 1015)], 0.01)
    first = _process(shot, tiny_model, attach=True)
    assert first.output.endswith("shot.difface.fix.usdc") and first.edits == ["/Shot/Head/Face:fix"]
    times, edited = composed_points(shot)
    k = 1010 - 1001
    np.testing.assert_array_equal(edited[k], key)                      # the keyframe, met exactly
    outside = (times < 1005) | (times > 1015)
    np.testing.assert_array_equal(edited[outside], base[outside])      # the rest, bit-identical
    assert not np.array_equal(edited[~outside], base[~outside])

    key2 = _edit_layer(tmp_path, "fix2", shot, 1030, [(1025, 1035)], -0.01)
    second = _process(shot, tiny_model, attach=True)
    assert second.edits == ["/Shot/Head/Face:fix2"]                    # fix already applied below
    times, chained = composed_points(shot)
    np.testing.assert_array_equal(chained[1030 - 1001], key2)
    np.testing.assert_array_equal(chained[k], key)                     # the first edit survives
    outside2 = (times < 1025) | (times > 1035)
    np.testing.assert_array_equal(chained[outside2], edited[outside2])
    assert not _process(shot, tiny_model).written                      # and the chain reruns as a no-op


def test_unconditional_without_audio(tmp_path, tiny_model):
    shot = tiny_shot(tmp_path, audio=False, tcps=25, start=101, seconds=1.0)
    summary = _process(shot, tiny_model, attach=True)
    times, points = composed_points(shot)
    np.testing.assert_array_equal(times, 101 + np.arange(25))
    assert summary.frames["/Shot/Head/Face"]["count"] == 25 and np.all(np.isfinite(points))


def _samples(layer: Sdf.Layer, path: str) -> tuple[list[float], np.ndarray]:
    times = layer.ListTimeSamplesForPath(path)
    values = [layer.QueryTimeSample(path, t) for t in times]
    if values and isinstance(values[0], Gf.Quatf):
        values = [[q.GetReal(), *q.GetImaginary()] for q in values]
    return list(times), np.asarray(values, np.float32)


def test_same_seed_bit_identical(tmp_path, tiny_model):
    """Two runs with one seed write the same animation, time sample for time sample; another seed
    writes another (so the comparison can see a difference)."""
    from difface_usd.stage.names import ORIENT_OP

    shot = tiny_shot(tmp_path, tcps=48)
    runs = {name: _process(shot, tiny_model, output=str(tmp_path / f"{name}.usdc"), seed=seed)
            for name, seed in (("a", 5), ("b", 5), ("c", 6))}
    layers = {name: Sdf.Layer.FindOrOpen(run.output) for name, run in runs.items()}
    n_frames = runs["a"].frames["/Shot/Head/Face"]["count"]
    for path in ("/Shot/Head{diffaceSample=sample0}Face.points", f"/Shot/Head{{diffaceSample=sample0}}.{ORIENT_OP}"):
        (ta, a), (tb, b), (tc, c) = (_samples(layers[n], path) for n in "abc")
        assert len(ta) == n_frames > 0 and ta == tb == tc, path
        assert a.tobytes() == b.tobytes(), path
        assert not np.array_equal(a, c), path


def _break_audio(folder):
    os.unlink(folder / "line.wav")


def _garbage_audio(folder):
    (folder / "line.wav").write_bytes(b"RIFF\x00\x00garbage")


def _silent_audio(folder):
    import soundfile

    soundfile.write(str(folder / "line.wav"), np.zeros(32000, np.float32), 16000)


def _audio_rel_to_mesh(folder):
    layer = Sdf.Layer.FindOrOpen(str(folder / "shot.usda"))
    rel = layer.GetRelationshipAtPath("/Shot/Head/Face.difface:audio")
    rel.targetPathList.explicitItems = [Sdf.Path("/Shot/Head")]
    layer.Save()


def _wrong_type(folder):
    layer = Sdf.Layer.FindOrOpen(str(folder / "shot.usda"))
    cube = Sdf.PrimSpec(layer.GetPrimAtPath("/Shot"), "Box", Sdf.SpecifierDef, "Cube")
    cube.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=["DiffaceFaceAPI"]))
    layer.Save()


def _keyframe_outside(folder):
    layer = Sdf.Layer.FindOrOpen(str(folder / "shot.usda"))
    face = layer.GetPrimAtPath("/Shot/Head/Face")
    face.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=["DiffaceEditAPI:late"]))
    keys = Sdf.AttributeSpec(face, "difface:edit:late:points", Sdf.ValueTypeNames.Point3fArray)
    layer.SetTimeSample(keys.path, 5000, [(0, 0, 0)] * 40)
    layer.Save()


def _broken_stage(folder):
    (folder / "shot.usda").write_text("#usda 1.0\ndef Xform \"Shot\" {\n  this is not usda\n")


BAD_INPUTS = [
    ("missing audio", _break_audio, AudioError, "line.wav"),
    ("undecodable audio", _garbage_audio, AudioError, "line.wav"),
    ("silent audio", _silent_audio, AudioError, "line.wav.*silent"),
    ("audio rel to a non-audio prim", _audio_rel_to_mesh, StageError, "/Shot/Head/Face: difface:audio targets /Shot/Head"),
    ("API on wrong prim type", _wrong_type, StageError, "/Shot/Box"),
    ("keyframe outside shot", _keyframe_outside, EditError, "/Shot/Head/Face"),
    ("stage fails to open", _broken_stage, StageError, "shot.usda"),
]


@pytest.mark.parametrize("label,breaker,error,names", BAD_INPUTS, ids=[b[0] for b in BAD_INPUTS])
def test_bad_input_one_clear_error_nothing_written(tmp_path, tiny_model, label, breaker, error, names):
    shot = tiny_shot(tmp_path)
    breaker(tmp_path)
    with refused_writing_nothing(tmp_path, error, names):
        _process(shot, tiny_model, attach=True)


def test_topology_mismatch_names_prim(tmp_path, tiny_model):
    shot = tiny_shot(tmp_path, n_vertices=30)
    before = digest_files(tmp_path)
    with pytest.raises(TopologyError, match="/Shot/Head/Face: mesh has 30 points"):
        _process(shot, tiny_model)
    assert digest_files(tmp_path) == before


def test_reordered_points_are_refused_with_the_prim_named():
    """The model's vertex count but another vertex order (a DCC re-export that renumbered points)."""
    from types import SimpleNamespace

    from difface_usd.assets import default_head
    from difface_usd.pipeline import check_topology

    head = default_head()
    model = SimpleNamespace(template=head.points, path="face.safetensors")

    def target(points):
        face = SimpleNamespace(path="/Shot/Head/Face", rest=points, face_indices=head.faces.ravel(),
                               face_counts=np.full(len(head.faces), 3))
        return SimpleNamespace(face=face)

    check_topology(target(head.points * 100.0), model)                       # another scale: fine
    shuffled = head.points[np.random.default_rng(3).permutation(len(head.points))]
    with pytest.raises(TopologyError, match="/Shot/Head/Face: .*not its vertex order"):
        check_topology(target(shuffled), model)


def test_same_order_on_another_scale_and_place_is_accepted():
    from difface_usd.assets import default_head
    from difface_usd.topology import MAX_STRETCH, neighbour_stretch

    head = default_head()
    moved = head.points * 100.0 + np.float32(3.0)                 # centimetres, elsewhere
    posed = head.pose(np.full((1, len(head.blendshapes)), 0.5))[0]  # every target half on
    assert neighbour_stretch(head.points, moved) == pytest.approx(1.0, abs=1e-4)
    assert neighbour_stretch(head.points, posed) < 1.5
    shuffled = head.points[np.random.default_rng(0).permutation(len(head.points))]
    assert neighbour_stretch(head.points, shuffled) > 5 * MAX_STRETCH


@pytest.mark.parametrize("output", ["nowhere/r.usdc", "head.usda", "line.wav"])
def test_unwritable_or_published_output_refused(tmp_path, tiny_model, output):
    shot = tiny_shot(tmp_path)
    before = digest_files(tmp_path)
    with pytest.raises(OutputError, match=os.path.basename(output)):
        _process(shot, tiny_model, output=str(tmp_path / output))
    assert digest_files(tmp_path) == before


def test_head_keyframe_and_attach_to_edit_layer(tmp_path, tiny_model):
    """A head-only edit (orient keyframe) in an edit layer; the result is attached into that layer."""
    shot = tiny_shot(tmp_path, tcps=30, start=1, seconds=1.5)
    _process(shot, tiny_model, attach=True)
    quat = Gf.Quatf(Gf.Rotation(Gf.Vec3d(0, 1, 0), 20).GetQuat())
    layer = Sdf.Layer.CreateNew(str(tmp_path / "turn.usda"))
    layer.timeCodesPerSecond = layer.framesPerSecond = 30
    head = Sdf.CreatePrimInLayer(layer, "/Shot/Head")
    head.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=["DiffaceEditAPI:turn"]))
    part = Sdf.AttributeSpec(head, "difface:edit:turn:part", Sdf.ValueTypeNames.Token, Sdf.VariabilityUniform)
    part.default = "head"
    keys = Sdf.AttributeSpec(head, "difface:edit:turn:orient", Sdf.ValueTypeNames.Quatf)
    layer.SetTimeSample(keys.path, 20, quat)
    layer.Save()
    root = Sdf.Layer.FindOrOpen(str(shot))
    root.subLayerPaths.insert(0, "./turn.usda")
    root.Save()
    _, face_before = composed_points(shot)
    summary = _process(shot, tiny_model, attach_to=str(tmp_path / "turn.usda"), seed=9)
    assert summary.attached_to == str(tmp_path / "turn.usda")
    assert Sdf.Layer.FindOrOpen(str(tmp_path / "turn.usda")).subLayerPaths[0] == "./shot.difface.turn.usdc"
    stage = Usd.Stage.Open(str(shot))
    assert stage.GetPrimAtPath("/Shot/Head").GetAttribute("xformOp:orient:difface").Get(20) == quat
    _, face_after = composed_points(shot)
    np.testing.assert_array_equal(face_after, face_before)            # part = head: the face is kept
    assert summary.edits == ["/Shot/Head:turn"]


def test_prim_filter_and_unknown_prim(tmp_path, tiny_model):
    shot = tiny_shot(tmp_path)
    with pytest.raises(StageError, match="/Shot/Nope"):
        _process(shot, tiny_model, prims=["/Shot/Nope"])
    with pytest.raises(StageError, match="/Shot/Audio: has neither"):
        _process(shot, tiny_model, prims=["/Shot/Audio"])
    assert _process(shot, tiny_model, prims=["/Shot/Head"]).prims == ["/Shot/Head/Face", "/Shot/Head"]


def test_subset_run_does_not_drop_other_results(tmp_path, tiny_model):
    """Two targets in one layer; rerunning one of them alone must not silently lose the other."""
    shot = tiny_shot(tmp_path, seconds=1.0)
    layer = Sdf.Layer.FindOrOpen(str(shot))
    other = Sdf.PrimSpec(layer.GetPrimAtPath("/Shot"), "Other", Sdf.SpecifierDef, "Xform")
    other.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=["DiffaceHeadAPI"]))
    rel = Sdf.RelationshipSpec(other, "difface:audio", custom=False)
    rel.targetPathList.explicitItems = [Sdf.Path("/Shot/Audio")]
    layer.Save()
    both = _process(shot, tiny_model)
    assert both.prims == ["/Shot/Head/Face", "/Shot/Head", "/Shot/Other"]
    before = digest_files(tmp_path)
    with pytest.raises(OutputError, match="/Shot/Other, which this run would drop"):
        _process(shot, tiny_model, prims=["/Shot/Head/Face"], seed=3)
    assert digest_files(tmp_path) == before
    alone = _process(shot, tiny_model, prims=["/Shot/Head/Face"], seed=3, output=str(tmp_path / "face_only.usdc"))
    assert alone.written and alone.prims == ["/Shot/Head/Face", "/Shot/Head"]


def test_usdz_stage_processes_but_cannot_be_attached_into(tmp_path, tiny_model):
    from pxr import UsdUtils

    src = tiny_shot(tmp_path / "src", seconds=1.0)
    package = tmp_path / "shot.usdz"
    UsdUtils.CreateNewUsdzPackage(str(src), str(package))
    before = digest_files(tmp_path)
    with pytest.raises(OutputError, match="usdz"):
        _process(package, tiny_model, attach=True)
    assert digest_files(tmp_path) == before                          # refused before anything was written
    summary = _process(package, tiny_model)
    assert summary.output == str(tmp_path / "shot.difface.usdc") and summary.frames["/Shot/Head/Face"]["count"] == 24
    assert digest_files(tmp_path)["shot.usdz"] == before["shot.usdz"]


def test_head_only_target_appends_to_existing_ops(tmp_path, tiny_model):
    """A lone DiffaceHeadAPI prim with its own translate: the result keeps that op and turns about the pivot."""
    from helpers_usd import write_wav

    write_wav(tmp_path / "line.wav", 1.0)
    stage = Usd.Stage.CreateNew(str(tmp_path / "asset.usda"))
    head = UsdGeom.Xform.Define(stage, "/Rig")
    head.AddTranslateOp().Set(Gf.Vec3d(0, 1.6, 0))
    head.GetPrim().ApplyAPI("DiffaceHeadAPI")
    head.GetPrim().GetAttribute("difface:pivot").Set(Gf.Vec3f(0, 0.1, 0))
    stage.SetDefaultPrim(head.GetPrim())
    stage.Save()
    shot = Usd.Stage.CreateNew(str(tmp_path / "shot.usda"))
    shot.SetTimeCodesPerSecond(24)
    shot.DefinePrim("/Rig").GetReferences().AddReference("./asset.usda")
    audio = shot.DefinePrim("/Audio", "SpatialAudio")
    audio.CreateAttribute("filePath", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath("./line.wav"))
    shot.GetPrimAtPath("/Rig").CreateRelationship("difface:audio").SetTargets(["/Audio"])
    shot.Save()
    summary = _process(tmp_path / "shot.usda", tiny_model, attach=True)
    assert summary.prims == ["/Rig"] and summary.frames["/Rig"]["count"] == 24
    composed = Usd.Stage.Open(str(tmp_path / "shot.usda"))
    rig = UsdGeom.Xformable(composed.GetPrimAtPath("/Rig"))
    assert [op.GetOpName() for op in rig.GetOrderedXformOps()] == [
        "xformOp:translate", "xformOp:translate:diffacePivot", "xformOp:orient:difface",
        "!invert!xformOp:translate:diffacePivot"]
    # Turning about the pivot: the pivot point itself stays where the asset's translate put it.
    for t in (0, 12, 23):
        m = rig.ComputeLocalToWorldTransform(t)
        np.testing.assert_allclose(m.Transform(Gf.Vec3d(0, 0.1, 0)), (0, 1.7, 0), atol=1e-6)
    assert not np.allclose(np.array(rig.ComputeLocalToWorldTransform(0)), np.array(rig.ComputeLocalToWorldTransform(23)))


def test_authored_output_layer_anchored_to_its_layer(tmp_path, tiny_model):
    shot = tiny_shot(tmp_path / "shots", seconds=1.0)
    layer = Sdf.Layer.FindOrOpen(str(shot))
    face = layer.GetPrimAtPath("/Shot/Head/Face")
    out = Sdf.AttributeSpec(face, "difface:outputLayer", Sdf.ValueTypeNames.Asset, Sdf.VariabilityUniform)
    out.default = Sdf.AssetPath("../results/take1.usdc")
    layer.Save()
    (tmp_path / "results").mkdir()
    before = digest_files(tmp_path)
    with pytest.raises(OutputError, match="/Shot/Head/Face.difface:outputLayer: .*take1.usdc lies outside"):
        _process(shot, tiny_model)                                   # outside the shot's folder: refused
    assert digest_files(tmp_path) == before
    summary = _process(shot, tiny_model, output_roots=[str(tmp_path / "results")])
    assert summary.output == str(tmp_path / "results" / "take1.usdc") and os.path.isfile(summary.output)


def test_synth_shot_refuses_a_taken_name_or_a_foreign_suffix_writing_nothing(tmp_path):
    from difface_usd.synth import synth_shot

    wav = write_wav(tmp_path / "line.wav", 1.0)
    (tmp_path / "take.difface.usdc").write_bytes(b"")   # any of the three files it would write
    before = digest_files(tmp_path)
    with pytest.raises(OutputError, match="take.difface.usdc: exists"):
        synth_shot(wav, tmp_path / "take.usda")
    with pytest.raises(OutputError, match="must be a .usdc, .usda, .usd file"):
        synth_shot(wav, tmp_path / "take.txt")
    assert digest_files(tmp_path) == before
