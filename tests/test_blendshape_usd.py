"""Blendshape output on real stages: the rig overlay, SkelAnimation results, validation, exports."""
import json

import numpy as np
import pytest
from click.testing import CliRunner
from pxr import Sdf, Usd, UsdGeom, UsdSkel, Vt

from difface_cli.main import cli
from difface_usd.assets import ARKIT_NAMES, default_head
from difface_usd.blendshapes import WeightSolver
from difface_usd.blendshapes.exports import LIVELINK_COLUMNS
from difface_usd.blendshapes.names import NameMapError
from difface_usd.errors import StageError
from difface_usd.pipeline import process_stage
from difface_usd.stage.export import export_curves
from difface_usd.stage.rig import write_rig_layer
from difface_usd.stage.shot import write_head_asset, write_shot
from difface_usd.stage.skel import RigError, output_tokens
from difface_usd.stage.stage_io import open_stage
from difface_usd.stage.validate import validate_stage
from helpers_engine import make_template
from helpers_usd import N_VERTICES, digest_files, refused_writing_nothing, tiny_head, write_wav

FACE = "/Shot/Head/Face"
HEAD = default_head()


def transfer_to_tiny(n_vertices=N_VERTICES):
    """Default-head points -> a tiny mesh whose vertices follow the head's first lip vertices."""
    ids = HEAD.regions["lips"][:n_vertices]
    return lambda points: points[..., ids, :] - HEAD.points[ids] + make_template(n_vertices)


tiny_transfer = transfer_to_tiny()


def rigged_shot(folder, *, output="blendShapes", samples=1, rig=True, n_vertices=N_VERTICES):
    folder.mkdir(parents=True, exist_ok=True)
    asset = tiny_head(folder / "head.usda", n_vertices)
    if rig:
        asset = write_rig_layer(asset, folder / "head.rig.usda", transfer=transfer_to_tiny(n_vertices)).layer
    wav = write_wav(folder / "line.wav")
    return write_shot(folder / "shot.usda", asset, audio=str(wav), duration=2.0, samples=samples, output=output)


def run(shot, model, **kw):
    return process_stage(shot, model=str(model), sampler="ddim", steps=3, **kw)


def composed(shot, layer=None):
    stage = Usd.Stage.Open(str(shot))
    if layer:
        stage.GetRootLayer().subLayerPaths.insert(0, str(layer))       # in memory: the shot stays untouched
    return stage


def anim_weights(stage):
    skel = UsdSkel.Cache().GetSkelQuery(UsdSkel.Skeleton(stage.GetPrimAtPath("/Shot/Head/DiffaceSkel")))
    attr = UsdSkel.Animation(skel.GetAnimQuery().GetPrim()).GetBlendShapeWeightsAttr()
    times = attr.GetTimeSamples()
    return np.array(times), np.array([np.asarray(attr.Get(t)) for t in times])


def test_output_tokens_come_from_the_schema():
    assert output_tokens() == ["points", "blendShapes", "both"]


def test_rig_overlay_of_the_default_head(tmp_path):
    asset = write_head_asset(tmp_path / "head.usda", HEAD.points, HEAD.faces, HEAD.pivot)
    before = digest_files(tmp_path)
    result = CliRunner().invoke(cli, ["rig", str(asset), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    assert digest_files(tmp_path)["head.usda"] == before["head.usda"]          # the published asset is only read
    layer = Sdf.Layer.FindOrOpen(summary["layer"])
    assert list(layer.subLayerPaths) == ["./head.usda"] and layer.defaultPrim == "Head"
    stage = Usd.Stage.Open(layer)
    assert stage.GetPrimAtPath("/Head").IsA(UsdSkel.Root)
    mesh = stage.GetPrimAtPath("/Head/Face")
    binding = UsdSkel.BindingAPI(mesh)
    assert list(binding.GetBlendShapesAttr().Get()) == list(ARKIT_NAMES)
    assert binding.GetInheritedSkeleton().GetPath() == "/Head/DiffaceSkel"
    query = UsdSkel.BlendShapeQuery(binding)
    weights = np.zeros(52, np.float32)
    weights[ARKIT_NAMES.index("jawOpen")] = 0.7
    sub_w, sub_i, sub_p = query.ComputeSubShapeWeights(Vt.FloatArray.FromNumpy(weights))
    points = UsdGeom.Mesh(mesh).GetPointsAttr().Get()
    query.ComputeDeformedPoints(sub_w, sub_i, sub_p, query.ComputeBlendShapePointIndices(),
                                query.ComputeSubShapePointOffsets(), points)
    np.testing.assert_allclose(np.asarray(points), HEAD.pose(weights), atol=1e-6)
    again = CliRunner().invoke(cli, ["rig", summary["layer"]])                 # a rigged mesh is not rigged twice
    assert isinstance(again.exception, RigError) and "already has UsdSkel blendshapes" in str(again.exception)


def test_rig_refuses_a_mesh_of_another_topology_without_transfer(tmp_path):
    asset = tiny_head(tmp_path / "head.usda")
    before = digest_files(tmp_path)
    with pytest.raises(RigError, match="/Head/Face: has 40 points, not the default head's 4834"):
        write_rig_layer(asset)
    assert digest_files(tmp_path) == before


def test_blendshapes_output_writes_weights_not_points(tmp_path, tiny_model):
    shot = rigged_shot(tmp_path / "bs")
    summary = run(shot, tiny_model)
    layer = Sdf.Layer.FindOrOpen(summary.output)
    assert layer.GetPropertyAtPath(FACE + ".points") is None
    record = layer.customLayerData["difface"]["targets"][FACE]["blendShapes"]
    assert record["output"] == "blendShapes" and record["targets"] == 52 and 0 < record["fitMeanMm"] < record["fitMaxMm"]
    stage = composed(shot, summary.output)
    mesh = stage.GetPrimAtPath(FACE)
    assert mesh.GetAttribute("points").GetNumTimeSamples() == 0
    times, weights = anim_weights(stage)
    np.testing.assert_array_equal(times, 1 + np.arange(48))              # 2 s at 24 tcps, from frame 1
    assert weights.shape == (48, 52) and np.isfinite(weights).all() and weights.min() >= 0 and weights.max() <= 1
    assert np.ptp(weights, axis=0).max() > 0                               # they move
    # the same seed as points: the weights are the solver's answer for exactly those points
    points_shot = rigged_shot(tmp_path / "pts", output="points")
    points_stage = composed(points_shot, run(points_shot, tiny_model).output)
    cache = points_stage.GetPrimAtPath(FACE).GetAttribute("points")
    cache = np.stack([np.asarray(cache.Get(t)) for t in times])
    rest = np.asarray(UsdGeom.Mesh(mesh).GetPointsAttr().Get())
    basis = np.stack([tiny_transfer(HEAD.points + HEAD.blendshapes[n]) - tiny_transfer(HEAD.points)
                      for n in ARKIT_NAMES])
    np.testing.assert_allclose(weights, WeightSolver(basis, rest).solve(cache[None])[0], atol=1e-6)
    assert not [p for p in validate_stage(stage) if p.check == "difface:SkelBinding"]


def test_both_writes_points_and_an_unbound_animation(tmp_path, tiny_model):
    shot = rigged_shot(tmp_path, output="both", samples=2)
    stage = composed(shot, run(shot, tiny_model).output)
    assert stage.GetPrimAtPath(FACE).GetAttribute("points").GetNumTimeSamples() == 48
    skel = stage.GetPrimAtPath("/Shot/Head/DiffaceSkel")
    assert not UsdSkel.BindingAPI(skel).GetAnimationSourceRel().GetTargets()   # the points already deform it
    takes = [export_curves(stage, take=k) for k in (0, 1)]
    assert all(t.source == "animation" for t in takes)
    assert not np.array_equal(takes[0].curves.weights, takes[1].curves.weights)
    with pytest.raises(StageError, match="no take 2"):
        export_curves(stage, take=2)


def test_export_csv_json_and_points_only_results(tmp_path, tiny_model):
    shot = rigged_shot(tmp_path, output="points")
    run(shot, tiny_model, attach=True)
    stage = open_stage(shot)
    result = export_curves(stage)
    assert result.source == "points" and result.curves.head_ypr.shape == (48, 3)
    out = CliRunner().invoke(cli, ["export", str(shot), "--format", "arkit-csv", "--json"])
    assert out.exit_code == 0, out.output
    csv_path = json.loads(out.output)["output"]
    rows = open(csv_path).read().splitlines()
    assert rows[0].split(",") == ["Timecode", "BlendShapeCount", *LIVELINK_COLUMNS] and len(rows) == 49
    first = rows[1].split(",")
    assert first[0] == "00:00:00:01.000" and first[1] == "61"
    np.testing.assert_allclose([float(v) for v in first[2:54]], result.curves.weights[0], atol=1e-5)
    np.testing.assert_allclose([float(v) for v in first[54:57]], result.curves.head_ypr[0], atol=1e-5)
    out = CliRunner().invoke(cli, ["export", str(shot), "--format", "json", "--take", "0"])
    assert out.exit_code == 0, out.output
    data = json.loads((tmp_path / "shot.take0.arkit.json").read_text())
    assert data["fps"] == 24.0 and len(data["blendShapes"]["jawOpen"]) == 48 and "yaw" in data["head"]


def _author(shot, **attrs):
    layer = Sdf.Layer.FindOrOpen(str(shot))
    stage = Usd.Stage.Open(layer)
    mesh = stage.GetPrimAtPath(FACE)
    for name, (type_name, value) in attrs.items():
        mesh.CreateAttribute(name, type_name, variability=Sdf.VariabilityUniform).Set(value)
    layer.Save()


def _rename_targets(shot, names):
    _author(shot, **{"skel:blendShapes": (Sdf.ValueTypeNames.TokenArray, names)})


def test_other_target_names_through_case_and_a_name_map(tmp_path, tiny_model):
    shot = rigged_shot(tmp_path)
    names = [n[0].upper() + n[1:] for n in ARKIT_NAMES]                    # Live Link spelling: matched as is
    names[ARKIT_NAMES.index("mouthClose")] = "CTRL_lipsTogether"
    names[ARKIT_NAMES.index("cheekPuff")] = "custom_puff"
    _rename_targets(shot, names)
    warnings = [str(p) for p in validate_stage(open_stage(shot)) if p.check == "difface:SkelBinding"]
    assert len(warnings) == 1 and "CTRL_lipsTogether, custom_puff take no ARKit channel" in warnings[0]
    (tmp_path / "map.json").write_text(json.dumps({"mouthClose": "CTRL_lipsTogether"}))
    _author(shot, **{"difface:blendShapeNameMap": (Sdf.ValueTypeNames.Asset, Sdf.AssetPath("./map.json"))})
    stage = composed(shot, run(shot, tiny_model).output)
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/Shot/Head/DiffaceAnimation"))
    shapes = list(anim.GetBlendShapesAttr().Get())
    assert "CTRL_lipsTogether" in shapes and "custom_puff" not in shapes and len(shapes) == 51
    assert export_curves(stage).curves.weights[:, ARKIT_NAMES.index("cheekPuff")].max() == 0.0


def _bad_map(shot):
    (shot.parent / "map.json").write_text(json.dumps({"jawOpenn": "JawOpen"}))
    _author(shot, **{"difface:blendShapeNameMap": (Sdf.ValueTypeNames.Asset, Sdf.AssetPath("./map.json"))})


def _missing_map(shot):
    _author(shot, **{"difface:blendShapeNameMap": (Sdf.ValueTypeNames.Asset, Sdf.AssetPath("./nope.json"))})


def _no_arkit(shot):
    _rename_targets(shot, [f"shape{i}" for i in range(52)])


def _count_mismatch(shot):
    _rename_targets(shot, list(ARKIT_NAMES[:51]))


def _bad_token(shot):
    _author(shot, **{"difface:output": (Sdf.ValueTypeNames.Token, "weights")})


BAD = [
    ("bad name map", _bad_map, NameMapError, "map.json: jawOpenn is not ARKit"),
    ("missing name map", _missing_map, RigError, "nope.json: name map not found"),
    ("no ARKit shapes", _no_arkit, NameMapError, "/Shot/Head/Face: none of its 52"),
    ("names and targets differ", _count_mismatch, RigError, "51 names but skel:blendShapeTargets 52"),
    ("unknown output token", _bad_token, RigError, "'weights' is not one of the allowed tokens points, blendShapes, both"),
]


@pytest.mark.parametrize("label,breaker,error,message", BAD, ids=[b[0] for b in BAD])
def test_bad_rigs_one_clear_error_nothing_written(tmp_path, tiny_model, label, breaker, error, message):
    shot = rigged_shot(tmp_path)
    breaker(shot)
    with refused_writing_nothing(tmp_path, error, message):
        run(shot, tiny_model, attach=True)
    errors = [p for p in validate_stage(open_stage(shot)) if p.severity == "error"]
    assert "difface:SkelBinding" in [p.check for p in errors]              # validate names the same problem


def test_blendshapes_without_a_rig_or_under_a_point_cache(tmp_path, tiny_model):
    shot = rigged_shot(tmp_path / "norig", rig=False)
    with pytest.raises(RigError, match="/Shot/Head/Face: has no UsdSkel blendshapes.*difface rig"):
        run(shot, tiny_model)
    problems = [p for p in validate_stage(open_stage(shot)) if p.check == "difface:SkelBinding"]
    assert [p.where for p in problems] == [FACE] and problems[0].severity == "error"
    shot = rigged_shot(tmp_path / "cached", output="points")
    run(shot, tiny_model, attach=True)
    _author(shot, **{"difface:output": (Sdf.ValueTypeNames.Token, "blendShapes")})
    before = digest_files(tmp_path / "cached")
    with pytest.raises(StageError, match="points are time-sampled in .*shot.difface.usdc.*would hide"):
        run(shot, tiny_model, output=str(tmp_path / "cached" / "other.usdc"))
    assert digest_files(tmp_path / "cached") == before


def test_changing_the_output_mode_rewrites_the_result(tmp_path, tiny_model):
    shot = rigged_shot(tmp_path, output="points")
    first = run(shot, tiny_model, attach=True)
    assert run(shot, tiny_model).written is False
    _author(shot, **{"difface:output": (Sdf.ValueTypeNames.Token, "blendShapes")})
    second = run(shot, tiny_model)
    assert second.written and second.request_hash != first.request_hash
    stage = open_stage(shot)
    assert stage.GetPrimAtPath(FACE).GetAttribute("points").GetNumTimeSamples() == 0
    assert anim_weights(stage)[1].shape == (48, 52)


def test_validate_reports_a_broken_animation_binding(tmp_path, tiny_model):
    shot = rigged_shot(tmp_path)
    run(shot, tiny_model, attach=True)
    layer = Sdf.Layer.FindOrOpen(str(shot))
    stage = Usd.Stage.Open(layer)
    stage.GetPrimAtPath("/Shot/Head/DiffaceAnimation").GetAttribute("blendShapes").Set(list(ARKIT_NAMES[:10]) + ["bogus"])
    problems = [str(p) for p in validate_stage(stage) if p.check == "difface:SkelBinding"]
    assert any("bogus is not a blendshape of /Shot/Head/Face" in p for p in problems)
    assert any("52 blendShapeWeights at time" in p and "for 11 blendShapes" in p for p in problems)


def test_a_character_of_another_topology_is_driven_by_arkit_weights(tmp_path):
    """The shipped model speaks on the default head; a 30-point character with ARKit targets takes
    the 52 weights solved there, by name, and no points."""
    shot = rigged_shot(tmp_path, n_vertices=30)
    assert not [p for p in validate_stage(open_stage(shot)) if p.severity == "error"]
    summary = process_stage(shot, sampler="ddim", steps=2)
    stage = composed(shot, summary.output)
    assert stage.GetPrimAtPath(FACE).GetAttribute("points").GetNumTimeSamples() == 0
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/Shot/Head/DiffaceAnimation"))
    assert list(anim.GetBlendShapesAttr().Get()) == list(ARKIT_NAMES)
    times, weights = anim_weights(stage)
    assert weights.shape == (48, 52) and 0 <= weights.min() and weights.max() <= 1
    assert np.ptp(weights[:, ARKIT_NAMES.index("jawOpen")]) > 0.05          # it speaks


def test_retargeting_needs_a_model_on_the_default_head(tmp_path, tiny_model):
    shot = rigged_shot(tmp_path, n_vertices=30)
    before = digest_files(tmp_path)
    with pytest.raises(RigError, match="/Shot/Head/Face: has 30 points, not the 40 of the face model"):
        run(shot, tiny_model)
    _author(shot, **{"difface:output": (Sdf.ValueTypeNames.Token, "both")})
    before = digest_files(tmp_path)
    with pytest.raises(RigError, match="output both also writes points"):
        process_stage(shot, sampler="ddim", steps=2)                       # shipped model: fails before sampling
    assert digest_files(tmp_path) == before


def test_keyframe_edit_on_a_blendshapes_result(tmp_path, tiny_model):
    """Edits keep what the weights pose outside their ranges, and meet the keyframe in points; in
    weights the keyframe is as exact as its pose lies in the targets' span (here: a rig pose)."""
    from difface_usd.stage.skel import posed_points

    shot = rigged_shot(tmp_path)
    run(shot, tiny_model, attach=True)
    _, before = anim_weights(open_stage(shot))
    truth = np.zeros(52, np.float32)
    truth[[ARKIT_NAMES.index("jawOpen"), ARKIT_NAMES.index("mouthPucker")]] = [0.8, 0.3]
    key = tiny_transfer(HEAD.pose(truth)).astype(np.float32)
    layer = Sdf.Layer.CreateNew(str(tmp_path / "fix.usda"))
    layer.timeCodesPerSecond = layer.framesPerSecond = 24.0
    face = Sdf.CreatePrimInLayer(layer, FACE)
    face.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=["DiffaceEditAPI:fix"]))
    keys = Sdf.AttributeSpec(face, "difface:edit:fix:points", Sdf.ValueTypeNames.Point3fArray)
    layer.SetTimeSample(keys.path, 20, Vt.Vec3fArray.FromNumpy(key))
    Sdf.AttributeSpec(face, "difface:edit:fix:ranges", Sdf.ValueTypeNames.Float2Array,
                      Sdf.VariabilityUniform).default = Vt.Vec2fArray([(15, 25)])
    layer.Save()
    root = Sdf.Layer.FindOrOpen(str(shot))
    root.subLayerPaths.insert(0, "./fix.usda")
    root.Save()
    assert run(shot, tiny_model, attach=True).edits == [f"{FACE}:fix"]
    stage = open_stage(shot)
    times, after = anim_weights(stage)
    np.testing.assert_allclose(after[19], truth, atol=1e-3)                 # frame 20: the keyframe's weights
    np.testing.assert_allclose(posed_points(stage.GetPrimAtPath(FACE), [20.0])[0], key, atol=1e-5)
    outside = (times < 15) | (times > 25)
    np.testing.assert_array_equal(after[outside], before[outside])          # kept bit for bit
    assert not np.allclose(after[~outside], before[~outside], atol=1e-3)


def test_export_solves_a_points_result_on_the_unrigged_default_head(tmp_path):
    from difface_usd.corpus.rig import speech_weights
    from difface_usd.corpus.style import SpeakingStyle
    from difface_usd.stage.timing import ShotTiming
    from difface_usd.stage.writer import TargetResult, write_result_layer

    asset = write_head_asset(tmp_path / "head.usda", HEAD.points, HEAD.faces, HEAD.pivot)
    shot = write_shot(tmp_path / "shot.usda", asset, audio=None, duration=1.0)
    phones = [("sil", 0.0, 0.2), ("m", 0.2, 0.3), ("aa", 0.3, 0.6), ("p", 0.6, 0.7), ("sil", 0.7, 1.0)]
    truth = np.clip(speech_weights(phones, 24, 24.0, SpeakingStyle(), np.random.default_rng(0)), 0, 1)
    write_result_layer(tmp_path / "shot.difface.usdc",
                       [TargetResult(ShotTiming(1.0, 24, 24.0), face_path=FACE, points=HEAD.pose(truth)[None])],
                       24.0, {"toolVersion": "test"})
    result = export_curves(composed(shot, tmp_path / "shot.difface.usdc"))
    assert result.source == "points" and result.curves.head_ypr is None
    np.testing.assert_allclose(result.curves.weights, truth, atol=2e-3)
