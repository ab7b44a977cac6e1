"""Regression tests of the hardening issue: reproducible layers in any folder, the last guard
against non-finite output, stale temporaries, output roots, tokens from the schema registry."""
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from pxr import Sdf

from difface_usd.errors import OutputError
from difface_usd.pipeline import process_stage
from difface_usd.stage.timing import ShotTiming
from difface_usd.stage.writer import TargetResult, build_result_layer
from helpers_usd import digest_files, tiny_shot


def _strings(value):
    if isinstance(value, dict):
        for v in value.values():
            yield from _strings(v)
    elif isinstance(value, (list, tuple)) or type(value).__name__ == "StringArray":
        for v in value:
            yield from _strings(v)
    elif isinstance(value, str):
        yield value


def test_same_shot_in_two_folders_gives_byte_identical_layers(tmp_path, tiny_model):
    """Two checkouts or farm nodes with other mounts: the result must not depend on where files are."""
    model = tmp_path / "models" / "tiny"
    shutil.copytree(tiny_model, model)
    outputs = []
    for name in ("node_a/show/seq", "node_b/elsewhere"):
        folder = tmp_path / name
        tiny_shot(folder, seconds=1.0, samples=2)
        layer = Sdf.Layer.FindOrOpen(str(folder / "shot.usda"))
        attr = Sdf.AttributeSpec(layer.GetPrimAtPath("/Shot/Head/Face"), "difface:model", Sdf.ValueTypeNames.Asset,
                                 Sdf.VariabilityUniform)
        shutil.copytree(model, folder / "tiny")
        attr.default = Sdf.AssetPath("./tiny")                   # authored relative, as a TD would
        layer.Save()
        outputs.append(process_stage(folder / "shot.usda", attach=True).output)
    a, b = (open(p, "rb").read() for p in outputs)
    assert a == b
    prov = dict(Sdf.Layer.FindOrOpen(outputs[0]).customLayerData["difface"])
    assert not [s for s in _strings(prov) if str(tmp_path) in s or (os.path.isabs(s) and os.path.exists(s))]
    assert prov["stage"] == "shot.usda"
    assert {p["model"] for t in prov["targets"].values() for p in t["engine"]["parts"].values()} == {"./tiny"}


def _result(points=None, orient=None):
    result = TargetResult(ShotTiming(1.0, 2, 24.0))
    if points is not None:
        result.face_path, result.points = "/Shot/Head/Face", points
    if orient is not None:
        result.head_path, result.orient = "/Shot/Head", orient
        result.pivot, result.head_ops = np.zeros(3, np.float32), []
    return result


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_last_guard_never_writes_non_finite_points_or_rotations(bad):
    points = np.zeros((1, 2, 4, 3), np.float32)
    points[0, 1, 2, 0] = bad
    with pytest.raises(OutputError, match="/Shot/Head/Face: the synthesized points hold NaN"):
        build_result_layer([_result(points=points)], 24.0, {})
    orient = np.tile(np.array([1, 0, 0, 0], np.float32), (1, 2, 1))
    orient[0, 0, 3] = bad
    with pytest.raises(OutputError, match="/Shot/Head: the synthesized rotations hold NaN"):
        build_result_layer([_result(orient=orient)], 24.0, {})
    build_result_layer([_result(points=np.zeros((1, 2, 4, 3), np.float32))], 24.0, {})   # finite: fine


def test_non_finite_synthesis_is_refused_and_nothing_written(tmp_path, tiny_model, monkeypatch):
    """Whatever the engine returns, NaN never reaches a layer (item 1's last guard, end to end)."""
    import difface_usd.engine.api as api

    real = api.synthesize

    def poisoned(*args, **kwargs):
        out = real(*args, **kwargs)
        out.face[:] = np.nan
        return out

    monkeypatch.setattr(api, "synthesize", poisoned)
    shot = tiny_shot(tmp_path, seconds=1.0)
    before = digest_files(tmp_path)
    with pytest.raises(OutputError, match="/Shot/Head/Face: the synthesized points hold NaN"):
        process_stage(shot, model=str(tiny_model), attach=True)
    assert digest_files(tmp_path) == before


KILLED_WRITER = """
import sys, time
from pathlib import Path
from difface_usd.atomic import replacing
with replacing(Path(sys.argv[1])) as tmp:
    tmp.write_bytes(b"half a layer")
    print(tmp, flush=True)
    time.sleep(60)
"""


def test_temp_of_a_killed_run_is_removed_at_the_next_run(tmp_path, tiny_model):
    shot = tiny_shot(tmp_path, seconds=1.0)
    dest = tmp_path / "shot.difface.usdc"
    writer = subprocess.Popen([sys.executable, "-c", KILLED_WRITER, str(dest)], stdout=subprocess.PIPE, text=True)
    left = writer.stdout.readline().strip()
    writer.send_signal(signal.SIGKILL)
    writer.wait()
    assert os.path.isfile(left) and not dest.exists()
    young = tmp_path / ".shot.difface.0123456789ab.tmp.usdc"     # another writer, busy right now: kept
    young.write_bytes(b"in progress")
    old = time.time() - 3600
    os.utime(left, (old, old))
    foreign = tmp_path / ".shot.difface.notours.tmp.usdc"        # not our naming pattern: kept
    foreign.write_bytes(b"x")
    os.utime(foreign, (old, old))
    process_stage(shot, model=str(tiny_model))
    assert not os.path.exists(left) and young.exists() and foreign.exists() and dest.is_file()


def test_output_roots_from_the_environment_and_the_command_line(tmp_path, tiny_model, monkeypatch):
    from click.testing import CliRunner

    from difface_cli.main import cli

    shot = tiny_shot(tmp_path / "shots" / "s1", seconds=1.0)
    layer = Sdf.Layer.FindOrOpen(str(shot))
    attr = Sdf.AttributeSpec(layer.GetPrimAtPath("/Shot/Head/Face"), "difface:outputLayer", Sdf.ValueTypeNames.Asset,
                             Sdf.VariabilityUniform)
    attr.default = Sdf.AssetPath("../../renders/s1.usdc")
    layer.Save()
    (tmp_path / "renders").mkdir()
    with pytest.raises(OutputError, match="lies outside the shot's folder"):
        process_stage(shot, model=str(tiny_model))
    monkeypatch.setenv("DIFFACE_OUTPUT_ROOTS", os.pathsep.join(["/nonexistent", str(tmp_path / "renders")]))
    assert process_stage(shot, model=str(tiny_model)).output == str(tmp_path / "renders" / "s1.usdc")
    monkeypatch.delenv("DIFFACE_OUTPUT_ROOTS")
    run = CliRunner().invoke(cli, ["process", str(shot), "--model", str(tiny_model), "--seed", "3", "--json",
                                   "--output-root", str(tmp_path / "renders")])
    assert run.exit_code == 0, run.output
    assert json.loads(run.output)["output"] == str(tmp_path / "renders" / "s1.usdc")
    # an explicit --output is the command line asking: allowed anywhere it may write
    elsewhere = tmp_path / "elsewhere.usdc"
    assert process_stage(shot, model=str(tiny_model), output=str(elsewhere)).output == str(elsewhere)


def test_allowed_tokens_come_from_the_schema_registry():
    from pxr import Usd

    from difface_usd.stage.tokens import allowed_tokens

    definition = Usd.SchemaRegistry().FindAppliedAPIPrimDefinition("DiffaceFaceAPI")
    assert allowed_tokens("DiffaceFaceAPI", "difface:sampler") == tuple(
        definition.GetAttributeDefinition("difface:sampler").GetMetadata("allowedTokens"))
    assert allowed_tokens("DiffaceSamplingAPI", "difface:conditioning") == ("audio", "unconditional")
    assert allowed_tokens("DiffaceEditAPI", "part") == ("face", "head", "both")        # multiple-apply base name
    assert allowed_tokens("SpatialAudio", "auralMode") == ("spatial", "nonSpatial")    # any schema, not only ours
    with pytest.raises(LookupError):
        allowed_tokens("DiffaceFaceAPI", "difface:seed")


def test_checkpoint_shape_mismatch_is_one_line_naming_the_file(tmp_path, tiny_model):
    from difface_usd.engine.checkpoints import load_model
    from difface_usd.errors import ModelError

    shutil.copytree(tiny_model, tmp_path / "m")
    config = json.loads((tmp_path / "m" / "face.json").read_text())
    config["architecture"]["channels"] = [8, 16]
    (tmp_path / "m" / "face.json").write_text(json.dumps(config))
    with pytest.raises(ModelError) as caught:
        load_model(tmp_path / "m" / "face")
    message = str(caught.value)
    assert "\n" not in message and message.startswith(str(tmp_path / "m" / "face.safetensors"))
    assert "has shape (16," in message and "expects (8," in message
