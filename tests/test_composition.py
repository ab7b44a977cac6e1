"""Layered shots: the newest result shows on the composed stage whatever the take counts, and
the check after every write (and `difface validate`) names a result that does not."""
import numpy as np
import pytest
from click.testing import CliRunner
from pxr import Sdf, Usd, Vt

from difface_cli.main import cli
from difface_usd.errors import OutputError
from difface_usd.pipeline import process_stage
from difface_usd.stage.composition import strongest_layer
from helpers_usd import digest_files, tiny_shot

FACE, HEAD = "/Shot/Head/Face", "/Shot/Head"
ORIENT = "xformOp:orient:difface"


def _outer_shot(folder, inner):
    """``folder/outer.usda`` sublayering ``inner`` (a shot that already carries its own result)."""
    layer = Sdf.Layer.CreateNew(str(folder / "outer.usda"))
    inner_layer = Sdf.Layer.FindOrOpen(str(inner))
    layer.timeCodesPerSecond = layer.framesPerSecond = inner_layer.timeCodesPerSecond
    layer.subLayerPaths.append("./" + inner.relative_to(folder).as_posix())
    layer.Save()
    return folder / "outer.usda"


def _shows(stage_path, output, start):
    """The composed stage's strongest points / orient opinions come from ``output``, and its
    points equal that layer's selected take."""
    stage = Usd.Stage.Open(str(stage_path))
    result = Sdf.Layer.FindOrOpen(output)
    for prop in (f"{FACE}.points", f"{HEAD}.{ORIENT}"):
        assert strongest_layer(stage, prop, start).identifier == result.identifier, prop
    own = np.asarray(result.QueryTimeSample(f"{HEAD}{{diffaceSample=sample0}}Face.points", start))
    np.testing.assert_array_equal(np.asarray(stage.GetAttributeAtPath(f"{FACE}.points").Get(start)), own)


@pytest.mark.parametrize("first,second", [(1, 3), (3, 1)])
def test_newer_result_two_sublayers_deep_wins_whatever_the_take_counts(tmp_path, tiny_model, first, second):
    inner = tiny_shot(tmp_path / "inner", samples=first, seconds=1.0)
    old = process_stage(inner, model=str(tiny_model), attach=True)
    outer = _outer_shot(tmp_path, inner)
    _shows(outer, old.output, 1.0)                      # the old result, two sublayers deep
    new = process_stage(outer, model=str(tiny_model), samples=second, seed=4, attach=True)
    assert new.written and not new.warnings
    _shows(outer, new.output, 1.0)
    report = CliRunner().invoke(cli, ["validate", str(outer), "--model", str(tiny_model), "--json"])
    assert "difface:ShadowedResult" not in report.output


@pytest.mark.parametrize("base,edit", [(1, 3), (3, 1)])
def test_edit_result_wins_over_the_result_it_edits(tmp_path, tiny_model, base, edit):
    shot = tiny_shot(tmp_path, seconds=1.0)
    process_stage(shot, model=str(tiny_model), samples=base, attach=True)
    layer = Sdf.Layer.CreateNew(str(tmp_path / "fix.usda"))
    layer.timeCodesPerSecond = layer.framesPerSecond = 24
    face = Sdf.CreatePrimInLayer(layer, FACE)
    face.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=["DiffaceEditAPI:fix"]))
    ranges = Sdf.AttributeSpec(face, "difface:edit:fix:ranges", Sdf.ValueTypeNames.Float2Array, Sdf.VariabilityUniform)
    ranges.default = [(5, 15)]
    layer.Save()
    root = Sdf.Layer.FindOrOpen(str(shot))
    root.subLayerPaths.insert(0, "./fix.usda")
    root.Save()
    summary = process_stage(shot, model=str(tiny_model), samples=edit, seed=2, attach=True)
    assert summary.edits == [f"{FACE}:fix"] and summary.output.endswith("shot.difface.fix.usdc")
    _shows(shot, summary.output, 1.0)


def _direct_points_layer(path, points, start=1.0):
    """A result as an older difface wrote a single take: points as direct opinions."""
    layer = Sdf.Layer.CreateNew(str(path))
    layer.timeCodesPerSecond = layer.framesPerSecond = 24
    face = Sdf.CreatePrimInLayer(layer, FACE)
    attr = Sdf.AttributeSpec(face, "points", Sdf.ValueTypeNames.Point3fArray)
    layer.SetTimeSample(attr.path, start, points)
    layer.customLayerData = {"difface": {"requestHash": "old", "targets": {FACE: {"prims": Vt.StringArray([FACE])}}}}
    layer.Save()
    return path


def test_direct_opinion_below_is_refused_before_sampling_and_reported(tmp_path, tiny_model, monkeypatch):
    inner = tiny_shot(tmp_path / "inner", seconds=1.0)
    stage = Usd.Stage.Open(str(inner))
    rest = np.asarray(stage.GetAttributeAtPath(f"{FACE}.points").Get())
    _direct_points_layer(tmp_path / "inner" / "old.usdc", rest + np.float32(0.01))
    inner_layer = Sdf.Layer.FindOrOpen(str(inner))
    inner_layer.subLayerPaths.append("./old.usdc")
    inner_layer.Save()
    outer = _outer_shot(tmp_path, inner)
    before = digest_files(tmp_path)

    import difface_usd.engine.api as api

    monkeypatch.setattr(api, "synthesize", lambda *a, **k: pytest.fail("sampled before the composition check"))
    with pytest.raises(OutputError, match=r"/Shot/Head/Face.points: the composed stage shows the opinion in "
                                          r".*old.usdc.*direct opinion"):
        process_stage(outer, model=str(tiny_model), samples=3, attach=True)
    assert digest_files(tmp_path) == before
    monkeypatch.undo()

    loose = process_stage(outer, model=str(tiny_model), output=str(tmp_path / "loose.usdc"))   # not attached
    assert loose.written and any("old.usdc" in w and "/Shot/Head/Face.points" in w for w in loose.warnings)

    report = CliRunner().invoke(cli, ["validate", str(inner), "--model", str(tiny_model), "--json"])
    assert report.exit_code == 0            # old.usdc is the only (and showing) result there
    root = Sdf.Layer.FindOrOpen(str(outer))
    root.subLayerPaths.insert(0, "./loose.usdc")
    root.Save()
    report = CliRunner().invoke(cli, ["validate", str(outer), "--model", str(tiny_model)])
    assert report.exit_code == 1
    assert "ERROR   /Shot/Head/Face: the composed stage shows the opinion in" in report.output
    assert "old.usdc, not the result" in report.output and "[difface:ShadowedResult]" in report.output
