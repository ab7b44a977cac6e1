"""Stage side without the engine: audio through Ar, time placement, reading targets, the writer."""
import os

import numpy as np
import pytest
from pxr import Sdf, Usd, UsdGeom, UsdMedia, UsdUtils

from difface_usd.errors import AudioError, EditError, OutputError, StageError
from difface_usd.stage.audio import read_shot_audio
from difface_usd.stage.edits import read_edits
from difface_usd.stage.request import find_targets
from difface_usd.stage.rotation import axis_angle_to_quat, quat_to_axis_angle
from difface_usd.stage.timing import ShotTiming, resample_frames, shot_for_duration
from difface_usd.stage.writer import TargetResult, build_result_layer, write_result_layer
from helpers_usd import digest_files, tiny_shot, write_wav


def _audio(stage_path, prim="/Shot/Audio"):
    stage = Usd.Stage.Open(str(stage_path))
    return read_shot_audio(UsdMedia.SpatialAudio(stage.GetPrimAtPath(prim)))


def test_audio_placed_with_start_and_media_offset(tmp_path):
    shot = tiny_shot(tmp_path, tcps=24, start=1001, media_offset=0.5, seconds=2.0)
    audio = _audio(shot)
    assert audio.start == 1001 and audio.media_offset == 0.5
    assert audio.duration == pytest.approx(1.5)
    assert shot_for_duration(audio.start, audio.duration, 24) == ShotTiming(1001.0, 36, 24.0)


def test_audio_anchored_to_authoring_layer_through_layer_offset(tmp_path):
    """Asset in its own folder authors ./line.wav and startTime 1; the shot references it at +1000."""
    asset_dir = tmp_path / "assets" / "char"
    asset_dir.mkdir(parents=True)
    write_wav(asset_dir / "line.wav", 1.0)
    asset = Usd.Stage.CreateNew(str(asset_dir / "char.usda"))
    clip = UsdMedia.SpatialAudio.Define(asset, "/Char/Audio")
    clip.CreateFilePathAttr(Sdf.AssetPath("./line.wav"))
    clip.CreateStartTimeAttr(Sdf.TimeCode(1))
    asset.SetDefaultPrim(asset.GetPrimAtPath("/Char"))
    asset.Save()
    shot = Usd.Stage.CreateNew(str(tmp_path / "shot.usda"))
    shot.DefinePrim("/Char").GetReferences().AddReference(
        Sdf.Reference("./assets/char/char.usda", layerOffset=Sdf.LayerOffset(1000)))
    shot.Save()
    audio = _audio(tmp_path / "shot.usda", "/Char/Audio")
    assert audio.file == str(asset_dir / "line.wav")
    assert audio.start == 1001


def test_audio_inside_usdz(tmp_path):
    shot = tiny_shot(tmp_path / "src", seconds=1.0)
    UsdUtils.CreateNewUsdzPackage(str(shot), str(tmp_path / "shot.usdz"))
    audio = _audio(tmp_path / "shot.usdz")
    assert audio.file.endswith("shot.usdz[line.wav]")
    assert audio.duration == pytest.approx(1.0)
    assert audio.sha256 == _audio(shot).sha256


def test_missing_audio_names_the_anchored_file(tmp_path):
    shot = tiny_shot(tmp_path)
    os.unlink(tmp_path / "line.wav")
    with pytest.raises(AudioError, match=str(tmp_path / "line.wav")):
        _audio(shot)


def test_undecodable_audio_names_the_file(tmp_path):
    shot = tiny_shot(tmp_path)
    (tmp_path / "line.wav").write_bytes(b"RIFF not really a wave file")
    with pytest.raises(AudioError, match="line.wav"):
        _audio(shot)


def test_media_offset_past_the_end(tmp_path):
    shot = tiny_shot(tmp_path, media_offset=5.0)
    with pytest.raises(AudioError, match="mediaOffset"):
        _audio(shot)


def test_api_on_wrong_prim_type_names_prim(tmp_path):
    stage = Usd.Stage.CreateInMemory()
    stage.DefinePrim("/Cube", "Cube").ApplyAPI("DiffaceFaceAPI")
    with pytest.raises(StageError, match="/Cube.*needs a Mesh"):
        find_targets(stage)


def test_face_pairs_with_head_above_it(tmp_path):
    stage = Usd.Stage.Open(str(tiny_shot(tmp_path)))
    (target,) = find_targets(stage)
    assert target.prims == ["/Shot/Head/Face", "/Shot/Head"]
    assert target.parts == ("face", "head")
    assert target.head.own_ops == []
    overridden = find_targets(stage, seed=7, samples=3)[0].settings
    assert (overridden.seed, overridden.samples) == (7, 3)


def test_unconditional_target_uses_stage_range(tmp_path):
    stage = Usd.Stage.Open(str(tiny_shot(tmp_path, audio=False, tcps=30, start=10, seconds=1.0)))
    (target,) = find_targets(stage)
    assert target.audio is None and target.shot == ShotTiming(10.0, 30, 30.0)


def test_keyframe_outside_shot_names_prim(tmp_path):
    stage = Usd.Stage.Open(str(tiny_shot(tmp_path, start=1001, seconds=1.0)))
    face = stage.GetPrimAtPath("/Shot/Head/Face")
    face.ApplyAPI("DiffaceEditAPI", "late")
    face.CreateAttribute("difface:edit:late:points", Sdf.ValueTypeNames.Point3fArray).Set(
        face.GetAttribute("points").Get(), 2000)
    (target,) = find_targets(stage)
    with pytest.raises(EditError, match="/Shot/Head/Face.difface:edit:late:points.*2000"):
        read_edits([face], target.shot, 40, set())


def test_resampling_preserves_shared_frames():
    values = np.random.default_rng(0).normal(size=(31, 4, 3)).astype(np.float32)
    out = resample_frames(values, 30, 60, 62)
    np.testing.assert_array_equal(out[::2][:31], values)
    assert np.allclose(out[1], 0.5 * (values[0] + values[1]), atol=1e-6)


def test_rotation_round_trip():
    rotvec = np.random.default_rng(1).normal(scale=0.3, size=(50, 3))
    np.testing.assert_allclose(quat_to_axis_angle(axis_angle_to_quat(rotvec)), rotvec, atol=1e-9)
    np.testing.assert_allclose(axis_angle_to_quat(np.zeros((1, 3))), [[1, 0, 0, 0]])


def _result(samples=2, n=5, start=1001.0):
    rng = np.random.default_rng(3)
    quats = axis_angle_to_quat(rng.normal(scale=0.1, size=(samples, n, 3))).astype(np.float32)
    return TargetResult(ShotTiming(start, n, 30.0), "/Shot/Head/Face", rng.normal(size=(samples, n, 6, 3)).astype(np.float32),
                        "/Shot/Head", quats, np.array([0, 1, 0], np.float32), ["xformOp:translate"])


def test_writer_layer_is_core_schema_overs_with_variants():
    layer = build_result_layer([_result()], 30.0, {"seed": 3, "edits": ["a", "b"]})
    assert (layer.timeCodesPerSecond, layer.framesPerSecond) == (30.0, 30.0)
    assert (layer.startTimeCode, layer.endTimeCode) == (1001.0, 1005.0)
    assert dict(layer.customLayerData["difface"])["seed"] == 3
    specs = []
    layer.Traverse(Sdf.Path.absoluteRootPath, lambda p: specs.append(layer.GetObjectAtPath(p)))
    prims = [s for s in specs if isinstance(s, Sdf.PrimSpec)]
    assert prims and all(s.specifier == Sdf.SpecifierOver and not s.typeName for s in prims)
    head = layer.GetPrimAtPath("/Shot/Head")
    assert [v.name for v in head.variantSets["diffaceSample"].variants] == ["sample0", "sample1"]
    assert head.variantSelections["diffaceSample"] == "sample0"
    assert list(head.properties["xformOpOrder"].default) == [
        "xformOp:translate", "xformOp:translate:diffacePivot", "xformOp:orient:difface",
        "!invert!xformOp:translate:diffacePivot"]
    assert "difface:" not in layer.ExportToString().split(")", 1)[1]    # no custom-schema properties


def test_written_layer_composes_with_extent(tmp_path):
    result = _result(samples=1)
    write_result_layer(tmp_path / "r.usdc", [result], 30.0, {})
    stage = Usd.Stage.CreateInMemory()
    stage.SetTimeCodesPerSecond(30)
    stage.GetRootLayer().subLayerPaths.append(str(tmp_path / "r.usdc"))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Shot/Head/Face"))
    for k, t in enumerate(result.shot.times):
        np.testing.assert_array_equal(np.asarray(mesh.GetPointsAttr().Get(t)), result.points[0, k])
        np.testing.assert_array_equal(np.asarray(mesh.GetExtentAttr().Get(t)),
                                      np.asarray(UsdGeom.PointBased.ComputeExtent(mesh.GetPointsAttr().Get(t))))
    assert os.listdir(tmp_path) == ["r.usdc"]         # the temporary file was renamed away


def test_writer_unwritable_destination_leaves_nothing(tmp_path):
    with pytest.raises(OutputError, match="missing"):
        write_result_layer(tmp_path / "missing" / "r.usdc", [_result()], 30.0, {})
    assert digest_files(tmp_path) == {}


def test_written_files_get_normal_permissions(tmp_path):
    umask = os.umask(0o022)
    try:
        write_result_layer(tmp_path / "r.usdc", [_result()], 30.0, {})
    finally:
        os.umask(umask)
    assert (tmp_path / "r.usdc").stat().st_mode & 0o777 == 0o644


def test_no_stage_module_imports_torch():
    import pkgutil
    import subprocess
    import sys

    import difface_usd.stage as stage_pkg

    modules = [f"difface_usd.stage.{m.name}" for m in pkgutil.iter_modules(stage_pkg.__path__)]
    code = "import sys\n" + "".join(f"import {m}\n" for m in modules) + "print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "False" and len(modules) >= 10


def test_authored_model_resolves_or_names_the_path(tmp_path):
    from difface_usd.errors import ModelError

    shot = tiny_shot(tmp_path)
    layer = Sdf.Layer.FindOrOpen(str(shot))
    attr = Sdf.AttributeSpec(layer.GetPrimAtPath("/Shot/Head/Face"), "difface:model", Sdf.ValueTypeNames.Asset,
                             Sdf.VariabilityUniform)
    attr.default = Sdf.AssetPath("./models/actor")
    layer.Save()
    with pytest.raises(ModelError, match=str(tmp_path / "models" / "actor")):
        find_targets(Usd.Stage.Open(str(shot)))
    (tmp_path / "models" / "actor").mkdir(parents=True)
    assert find_targets(Usd.Stage.Open(str(shot)))[0].settings.model == str(tmp_path / "models" / "actor")


def test_two_face_meshes_under_one_head_refused(tmp_path):
    stage = Usd.Stage.Open(str(tiny_shot(tmp_path)))
    extra = UsdGeom.Mesh.Define(stage, "/Shot/Head/Teeth")
    extra.CreatePointsAttr([(0, 0, 0)] * 3)
    extra.GetPrim().ApplyAPI("DiffaceFaceAPI")
    with pytest.raises(StageError, match="/Shot/Head: 2 DiffaceFaceAPI meshes"):
        find_targets(stage)


def test_validate_reports_instead_of_raising(tmp_path):
    from difface_usd.stage.validate import difface_problems

    stage = Usd.Stage.Open(str(tiny_shot(tmp_path)))
    UsdGeom.Mesh.Define(stage, "/Shot/Head/Teeth").GetPrim().ApplyAPI("DiffaceFaceAPI")
    (problem,) = difface_problems(stage)
    assert (problem.severity, problem.where, problem.check) == ("error", "/Shot/Head", "difface:Targets")
