"""The process / validate / synth / env commands, as a TD or a farm wrapper runs them."""
import json
import os
import subprocess
import sys

import pytest
from click.testing import CliRunner
from pxr import Sdf, Usd

from difface_cli.main import cli
from difface_usd.assets import default_head
from difface_usd.errors import TopologyError
from helpers_usd import composed_points, digest_files, tiny_head, tiny_shot, write_wav


def _difface(*args, env=None):
    return subprocess.run([sys.executable, "-m", "difface_cli.main", *map(str, args)], capture_output=True,
                          text=True, env=env)


def test_env_makes_schemas_visible_to_a_plain_usd_process():
    env_vars = json.loads(_difface("env", "--json").stdout)
    env = {**os.environ, **env_vars}
    probe = "from pxr import Usd; print(Usd.SchemaRegistry().FindAppliedAPIPrimDefinition('DiffaceFaceAPI') is not None)"
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=env, cwd="/")
    assert out.stdout.strip() == "True"
    plain = {k: v for k, v in os.environ.items() if k != "PXR_PLUGINPATH_NAME"}
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, env=plain, cwd="/")
    assert out.stdout.strip() == "False"                  # the variable is what makes the difference
    sh = _difface("env").stdout
    assert sh.startswith('export PXR_PLUGINPATH_NAME="') and env_vars["PXR_PLUGINPATH_NAME"] in sh


def test_process_json_then_noop(tmp_path, tiny_model):
    shot = tiny_shot(tmp_path, tcps=30, start=1001, media_offset=0.5)
    run = _difface("process", shot, "--model", tiny_model, "--samples", "2", "--seed", "3", "--sampler", "ddim",
                   "--steps", "3", "--attach", "--json")
    assert run.returncode == 0, run.stderr
    summary = json.loads(run.stdout)
    assert summary["written"] and summary["attachedTo"] == str(shot) and summary["samples"] == 2
    assert summary["layersWritten"] == [summary["output"], str(shot)]
    assert summary["frames"]["/Shot/Head/Face"] == {"start": 1001.0, "end": 1045.0, "count": 45,
                                                    "timeCodesPerSecond": 30.0}
    prov = dict(Sdf.Layer.FindOrOpen(summary["output"]).customLayerData["difface"])
    assert (prov["seed"], prov["sampler"], prov["steps"], prov["samples"]) == (3, "ddim", 3, 2)
    again = json.loads(_difface("process", shot, "--model", tiny_model, "--samples", "2", "--seed", "3",
                                "--sampler", "ddim", "--steps", "3", "--attach", "--json").stdout)
    assert again["unchanged"] and again["requestHash"] == summary["requestHash"] and again["layersWritten"] == []


def test_process_bad_audio_exits_nonzero_with_one_message(tmp_path, tiny_model):
    shot = tiny_shot(tmp_path)
    os.unlink(tmp_path / "line.wav")
    before = digest_files(tmp_path)
    run = _difface("process", shot, "--model", tiny_model)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        f"difface: error: {tmp_path / 'line.wav'}: audio file not found (filePath of /Shot/Audio)"]
    assert digest_files(tmp_path) == before


def test_validate_clean_and_broken(tmp_path, tiny_model):
    shot = tiny_shot(tmp_path)
    clean = CliRunner().invoke(cli, ["validate", str(shot), "--model", str(tiny_model)])
    assert clean.exit_code == 0, clean.output
    assert "0 error(s)" in clean.output

    layer = Sdf.Layer.FindOrOpen(str(shot))
    scope = Sdf.PrimSpec(layer.GetPrimAtPath("/Shot"), "Box", Sdf.SpecifierDef, "Scope")   # not Xformable
    scope.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=["DiffaceHeadAPI"]))
    face = layer.GetPrimAtPath("/Shot/Head/Face")
    face.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=["DiffaceEditAPI:late"]))
    keys = Sdf.AttributeSpec(face, "difface:edit:late:points", Sdf.ValueTypeNames.Point3fArray)
    layer.SetTimeSample(keys.path, 9000, [(0, 0, 0)] * 40)
    layer.Save()
    os.unlink(tmp_path / "line.wav")
    broken = CliRunner().invoke(cli, ["validate", str(shot), "--model", str(tiny_model), "--json"])
    assert broken.exit_code == 1
    report = json.loads(broken.output)
    where = {(p["where"], p["check"]) for p in report["problems"]}
    assert ("/Shot/Box", "difface:ApiPrimType") in where
    assert (str(tmp_path / "line.wav"), "difface:Target") in where
    assert any(p["check"].startswith("usdUtilsValidators:") and "line.wav" in p["message"]
               for p in report["problems"])                       # USD's own validators ran too


def test_validate_topology_against_model(tmp_path, tiny_model):
    shot = tiny_shot(tmp_path, n_vertices=30)
    run = CliRunner().invoke(cli, ["validate", str(shot), "--model", str(tiny_model)])
    assert run.exit_code == 1
    assert "/Shot/Head/Face: mesh has 30 points, the face model expects 40" in run.output


def test_synth_builds_and_processes_a_shot(tmp_path, tiny_model):
    wav = write_wav(tmp_path / "line.wav", 1.5)
    head = tiny_head(tmp_path / "head.usda")
    out = tmp_path / "shots" / "take.usda"
    out.parent.mkdir()
    run = CliRunner().invoke(cli, ["synth", str(wav), "-o", str(out), "--head-asset", str(head), "--tcps", "30",
                                   "--model", str(tiny_model), "--json"])
    assert run.exit_code == 0, run.output
    summary = json.loads(run.output)
    assert summary["attachedTo"] == str(out) and summary["output"] == str(out.with_name("take.difface.usdc"))
    times, points = composed_points(out)
    assert len(times) == 45 and times[0] == 1 and points.shape == (45, 40, 3)


def test_synth_failure_leaves_nothing(tmp_path, tiny_model):
    """The default head does not match the tiny model: one error, and no shot or asset left over."""
    wav = write_wav(tmp_path / "line.wav", 1.0)
    before = digest_files(tmp_path)
    run = CliRunner().invoke(cli, ["synth", str(wav), "-o", str(tmp_path / "take.usda"), "--model", str(tiny_model)])
    assert isinstance(run.exception, TopologyError) and "/Shot/Head/Face" in str(run.exception)
    assert digest_files(tmp_path) == before


def test_demo_on_the_default_head(tmp_path):
    """`difface demo` end to end (no render): needs a model of the default head's size, trained here."""
    from difface_usd.shipped import DEMO_AUDIO
    from difface_usd.engine.training import TrainConfig, train
    from helpers_engine import make_dataset

    if not DEMO_AUDIO.is_file():
        pytest.skip("the bundled demo clip is not in this checkout")
    head = default_head()
    clips = make_dataset(n_clips=3, n_vertices=len(head.points), seconds=1.5, template=head.points)
    for part in ("face", "head"):
        train(clips, tmp_path / "model", TrainConfig(part=part, steps=10, batch_size=2, window=30, channels=[8, 16],
                                                     encoder="logmel", diffusion_steps=20, sampler="ddim",
                                                     sample_steps=3, val_every=10_000, save_every=10_000),
              progress=False)
    run = CliRunner().invoke(cli, ["demo", "--out", str(tmp_path / "demo"), "--model", str(tmp_path / "model"),
                                   "--no-render", "--json"])
    assert run.exit_code == 0, run.output
    report = json.loads(run.output)
    assert report["process"]["samples"] == 3 and report["preview"] is None
    stage = Usd.Stage.Open(report["shot"])
    assert stage.GetPrimAtPath("/Shot/Head").GetVariantSet("diffaceSample").GetVariantNames() == ["sample0", "sample1", "sample2"]
    character = report["character"]                       # the second, bound character talks too
    assert character["process"]["prims"] == ["/Shot/Head/Geo", "/Shot/Head"] and character["preview"] is None
    character_stage = Usd.Stage.Open(character["shot"])
    points = character_stage.GetPrimAtPath("/Shot/Head/Geo").GetAttribute("points")
    assert len(points.GetTimeSamples()) > 100 and len(points.Get(points.GetTimeSamples()[0])) == character["points"]


def test_validate_and_env_stay_light(tmp_path):
    """No torch for the commands a launcher or a pre-flight check runs.

    The shot is on the default head, so it also validates cleanly against the shipped models.
    """
    from difface_usd.stage.shot import write_head_asset, write_shot

    head = default_head()
    asset = write_head_asset(tmp_path / "head.usda", head.points, head.faces, head.pivot)
    shot = write_shot(tmp_path / "shot.usda", asset, audio=str(write_wav(tmp_path / "line.wav")), duration=2.0)
    code = ("import sys\nfrom click.testing import CliRunner\nfrom difface_cli.main import cli\n"
            f"r1 = CliRunner().invoke(cli, ['validate', {str(shot)!r}])\nr2 = CliRunner().invoke(cli, ['env'])\n"
            "print(r1.exit_code, r2.exit_code, 'torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.stdout.split() == ["0", "0", "False"], out.stdout + out.stderr
