"""`difface edit add|list|disable|enable|remove` on real shots, then `process` on the composed stage."""
import json
import os

import numpy as np
import pytest
from click.testing import CliRunner
from pxr import Sdf, Usd, UsdGeom

from difface_cli.main import cli
from difface_usd.errors import EditError, OutputError
from difface_usd.pipeline import process_stage
from difface_usd.stage.edit_authoring import PARTS, EditRequest, KeySource, add_edit, parse_key, parse_range
from difface_usd.stage.edit_manage import list_edits, remove_edit, set_enabled
from helpers_usd import composed_points, digest_files, tiny_shot


def _sublayers(path):
    layer = Sdf.Layer.FindOrOpen(str(path))            # held while its list proxy is read
    return list(layer.subLayerPaths)


def _run(*args):
    result = CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return result.output


def _processed(tmp_path, model):
    shot = tiny_shot(tmp_path, tcps=24, start=1001, seconds=2.0)
    process_stage(shot, model=str(model), attach=True)
    return shot


def _sculpt(path, points):
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.Mesh.Define(stage, "/Sculpt").GetPointsAttr().Set(points)
    stage.GetRootLayer().Export(str(path))
    return path


def test_parts_come_from_the_schema():
    layer = Sdf.Layer.FindOrOpen(str(__import__("difface_usd_schemas").SCHEMA_SOURCE))
    assert PARTS == tuple(layer.GetPrimAtPath("/DiffaceEditAPI").properties["part"].GetInfo("allowedTokens"))


def test_key_and_range_parsing():
    assert parse_key("40") == KeySource(40.0)
    assert parse_key("40=12") == KeySource(40.0, from_frame=12.0)
    k = parse_key("40=pose.usda:/Head/Face@7")
    assert (k.file, k.prim, k.time) == (os.path.abspath("pose.usda"), "/Head/Face", 7.0)
    assert parse_range("10:20") == (10.0, 20.0)
    for bad in ("nan", "40=inf", "x=3"):
        with pytest.raises(EditError):
            parse_key(bad)
    for bad in ("20:10", "10", "nan:3"):
        with pytest.raises(EditError):
            parse_range(bad)


def test_keyframe_and_in_between_from_the_command_line(tmp_path, tiny_model):
    """Two stacked edits authored by the CLI: keys met exactly, the rest bit-identical, published untouched."""
    shot = _processed(tmp_path, tiny_model)
    _, base = composed_points(shot)
    head_before = (tmp_path / "head.usda").read_bytes()
    result_before = (tmp_path / "shot.difface.usdc").read_bytes()

    sculpt = _sculpt(tmp_path / "pose.usda", base[9] + np.float32(0.01))
    out = json.loads(_run("edit", "add", shot, "--name", "fix", "--part", "face", "--range", "1005:1015",
                          "--key", f"1010={sculpt}", "--key", "1013=1030", "--json"))
    assert out["layer"].endswith("shot.edit.fix.usda") and out["faceKeys"] == [1010.0, 1013.0]
    assert _sublayers(shot)[:2] == ["./shot.edit.fix.usda", "./shot.difface.usdc"]
    edit_layer = Sdf.Layer.FindOrOpen(out["layer"])
    assert edit_layer.timeCodesPerSecond == 24 and edit_layer.framesPerSecond == 24

    first = process_stage(shot, model=str(tiny_model), attach=True)
    assert first.edits == ["/Shot/Head/Face:fix"]
    times, edited = composed_points(shot)
    np.testing.assert_array_equal(edited[9], base[9] + np.float32(0.01))
    np.testing.assert_array_equal(edited[12], base[29])                 # --key 1013=1030
    outside = (times < 1005) | (times > 1015)
    np.testing.assert_array_equal(edited[outside], base[outside])

    _run("edit", "add", shot, "--name", "ib", "--part", "face", "--range", "1025:1035")
    assert _sublayers(shot)[0] == "./shot.edit.ib.usda"   # above fix's result
    second = process_stage(shot, model=str(tiny_model), attach=True)
    assert second.edits == ["/Shot/Head/Face:ib"]
    times, chained = composed_points(shot)
    np.testing.assert_array_equal(chained[9], edited[9])
    outside2 = (times < 1025) | (times > 1035)
    np.testing.assert_array_equal(chained[outside2], edited[outside2])
    assert not np.array_equal(chained[~outside2], edited[~outside2])

    listed = {e["name"]: e for e in json.loads(_run("edit", "list", shot, "--json"))["edits"]}
    assert listed["fix"]["appliedBy"] == [first.output] and listed["ib"]["appliedBy"] == [second.output]
    assert listed["fix"]["faceKeys"] == [1010.0, 1013.0] and listed["ib"]["ranges"] == [[1025.0, 1035.0]]
    assert (tmp_path / "head.usda").read_bytes() == head_before                     # published: untouched
    assert (tmp_path / "shot.difface.usdc").read_bytes() == result_before


def test_disable_detaches_results_and_process_reapplies_the_rest(tmp_path, tiny_model):
    shot = _processed(tmp_path, tiny_model)
    _, base = composed_points(shot)
    add_edit(shot, EditRequest("fix", part="face", ranges=[(1005, 1015)], keys=[KeySource(1010, from_frame=1030)]))
    process_stage(shot, model=str(tiny_model), attach=True)
    add_edit(shot, EditRequest("ib", part="face", ranges=[(1025, 1035)]))
    process_stage(shot, model=str(tiny_model), attach=True)

    change = set_enabled(shot, "fix", False)
    assert {os.path.basename(p) for p in change.detached} == {"shot.difface.fix.usdc", "shot.difface.ib.usdc"}
    times, now = composed_points(shot)
    np.testing.assert_array_equal(now, base)                       # back to the first result
    states = {e.name: (e.enabled, e.applied_by) for e in list_edits(shot)}
    assert states == {"fix": (False, []), "ib": (True, [])}
    again = process_stage(shot, model=str(tiny_model), attach=True)
    assert again.edits == ["/Shot/Head/Face:ib"]
    _, now = composed_points(shot)
    np.testing.assert_array_equal(now[:20], base[:20])             # fix's frames are gone

    set_enabled(shot, "fix", True)
    assert [e.applied_by for e in list_edits(shot) if e.name == "fix"] == [[]]
    removed = remove_edit(shot, "ib")
    assert {os.path.basename(p) for p in removed.detached} == {"shot.difface.ib.usdc", "shot.edit.ib.usda"}
    assert "./shot.edit.ib.usda" not in _sublayers(shot)
    assert (tmp_path / "shot.edit.ib.usda").is_file()              # files stay on disk


def test_head_edit_goes_on_the_head_prim(tmp_path, tiny_model):
    shot = _processed(tmp_path, tiny_model)
    added = add_edit(shot, EditRequest("turn", part="head", ranges=[(1010, 1020)], keys=[KeySource(1015)]))
    assert added.prims == ["/Shot/Head"] and added.head_keys == [1015.0] and added.face_keys == []
    summary = process_stage(shot, model=str(tiny_model), attach=True)
    assert summary.edits == ["/Shot/Head:turn"]


@pytest.mark.parametrize("request_kw,error,match", [
    (dict(name="bad name"), EditError, "plain identifier"),
    (dict(name="k", keys=[KeySource(999)]), EditError, "outside the shot"),
    (dict(name="k", keys=[KeySource(1010.5)]), EditError, "between its frames"),
    (dict(name="k", ranges=[(2000, 2010)]), EditError, "outside the shot"),
    (dict(name="k", ranges=[(float("nan"), 1010)]), EditError, "finite"),
    (dict(name="k", part="hand"), EditError, "expected one of"),
    (dict(name="k", prim="/Shot/Nope"), Exception, "not a difface"),
])
def test_bad_requests_write_nothing(tmp_path, tiny_model, request_kw, error, match):
    shot = _processed(tmp_path, tiny_model)
    before = digest_files(tmp_path)
    with pytest.raises(error, match=match):
        add_edit(shot, EditRequest(**request_kw))
    assert digest_files(tmp_path) == before


def test_bad_sculpts_and_clashes_write_nothing(tmp_path, tiny_model):
    shot = _processed(tmp_path, tiny_model)
    _, base = composed_points(shot)
    short = _sculpt(tmp_path / "short.usda", base[0][:10])
    nan = base[0].copy()
    nan[3, 1] = np.nan
    broken = _sculpt(tmp_path / "nan.usda", nan)
    before = digest_files(tmp_path)
    with pytest.raises(EditError, match="0 meshes with 40 points"):
        add_edit(shot, EditRequest("k", part="face", keys=[KeySource(1010, file=str(short))]))
    with pytest.raises(EditError, match="NaN"):
        add_edit(shot, EditRequest("k", part="face", keys=[KeySource(1010, file=str(broken))]))
    assert digest_files(tmp_path) == before
    add_edit(shot, EditRequest("k", part="face", ranges=[(1005, 1010)]))
    with pytest.raises(EditError, match="already has an edit"):
        add_edit(shot, EditRequest("k", part="face", layer=str(tmp_path / "other.usda")))
    with pytest.raises(OutputError, match="exists"):
        add_edit(shot, EditRequest("k2", part="face", layer=str(tmp_path / "short.usda")))


def test_cli_error_is_one_line(tmp_path, tiny_model):
    shot = _processed(tmp_path, tiny_model)
    import subprocess
    import sys
    run = subprocess.run([sys.executable, "-m", "difface_cli.main", "edit", "add", str(shot), "--name", "k",
                          "--key", "5000"], capture_output=True, text=True)
    assert run.returncode == 2 and run.stderr.startswith("difface: error: --key 5000") and run.stderr.count("\n") == 1
