"""`difface personalize` on real take files: a model folder a shot selects, refusals that write nothing."""
import json
import shutil

import numpy as np
import pytest
import soundfile as sf
from click.testing import CliRunner
from pxr import Gf, Usd, UsdGeom

from difface_cli.main import cli
from difface_usd.errors import AudioError, ModelError, OutputError, StageError, TopologyError
from difface_usd.personalize import PersonalizeRequest, personalize
from difface_usd.stage.take import write_take
from helpers_engine import make_clip
from helpers_usd import N_VERTICES, digest_files, tiny_faces, tiny_shot


def _take(folder, *, seconds=4.0, audio_seconds=None, vertices=None, name="take", tcps=30.0):
    clip = make_clip(3, N_VERTICES, max(seconds, audio_seconds or 0), subject="new")
    n_audio = int(round((audio_seconds or seconds) * clip.sample_rate))
    sf.write(str(folder / f"{name}.wav"), clip.audio[:n_audio], clip.sample_rate)
    frames = clip.vertices[: int(round(seconds * 30))] if vertices is None else vertices
    if tcps != 30.0:
        from difface_usd.stage.timing import resample_frames
        frames = resample_frames(frames, 30.0, tcps, int(round(len(frames) / 30.0 * tcps)))
    write_take(folder / f"{name}.usda", vertices=frames, faces=tiny_faces(), tcps=tcps,
               audio=str(folder / f"{name}.wav"), rest=clip.template)
    return folder / f"{name}.usda"


def test_personalize_writes_a_model_folder_a_shot_selects(tmp_path, tiny_model):
    take = _take(tmp_path, tcps=24.0)
    out = tmp_path / "actor_model"
    seen = []
    summary = personalize(PersonalizeRequest([str(take)], str(out), name="newbie", steps=6, base=str(tiny_model)),
                          progress=lambda step: seen.append((step.step, step.total)))
    assert seen[-1] == (6, 6) and len(seen) == 6
    assert summary.takes[0]["seconds"] == pytest.approx(4.0) and summary.val_seconds == pytest.approx(1.0)
    assert set(summary.validation) == {"generalised", "personalised"} and summary.val_loss is not None
    face = json.loads((out / "face.json").read_text())
    assert face["styles"][-1] == "newbie" and (out / "head.safetensors").is_file()
    assert json.loads((out / "personalize.json").read_text())["style"] == "newbie"

    shot = tiny_shot(tmp_path / "shot")                       # a shot selects it: difface:model + difface:style
    stage = Usd.Stage.Open(str(shot))
    mesh = stage.GetPrimAtPath("/Shot/Head/Face")
    from pxr import Sdf
    mesh.CreateAttribute("difface:model", Sdf.ValueTypeNames.Asset, False, Sdf.VariabilityUniform).Set(str(out))
    mesh.CreateAttribute("difface:style", Sdf.ValueTypeNames.String, False, Sdf.VariabilityUniform).Set("newbie")
    stage.GetRootLayer().Save()
    from difface_usd.pipeline import process_stage
    result = process_stage(shot)
    engine = dict(Sdf.Layer.FindOrOpen(result.output).customLayerData["difface"])["targets"]["/Shot/Head/Face"]
    assert engine["engine"]["parts"]["face"]["style"] == "newbie"


def test_resume_and_json(tmp_path, tiny_model):
    take = _take(tmp_path)
    out = tmp_path / "m"
    personalize(PersonalizeRequest([str(take)], str(out), steps=4, base=str(tiny_model)))
    run = CliRunner().invoke(cli, ["personalize", str(take), "--out", str(out), "--steps", "6", "--model",
                                   str(tiny_model), "--json"], catch_exceptions=False)
    assert run.exit_code == 0, run.output
    summary = json.loads(run.output)
    assert summary["steps"] == 6 and json.loads((out / "face.json").read_text())["training"]["completed_steps"] == 6
    with pytest.raises(OutputError, match="another style"):
        personalize(PersonalizeRequest([str(take)], str(out), name="someone_else", steps=6, base=str(tiny_model)))
    with pytest.raises(OutputError, match="does not exist"):
        personalize(PersonalizeRequest([str(take)], str(tmp_path / "missing" / "m"), steps=2, base=str(tiny_model)))
    assert not (tmp_path / "missing").exists()
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match="not empty"):
        personalize(PersonalizeRequest([str(take)], str(tmp_path / "busy"), steps=2, base=str(tiny_model)))


@pytest.mark.parametrize("make,error,match", [
    (lambda d: _take(d, seconds=2.5), StageError, "at least 3 s"),
    (lambda d: _take(d, seconds=4.0, audio_seconds=3.5), AudioError, "more than a frame short"),
    (lambda d: _take(d, vertices=make_clip(3, N_VERTICES + 2, 4.0).vertices), TopologyError, "no character binding"),
])
def test_bad_takes_are_refused_and_nothing_written(tmp_path, tiny_model, make, error, match):
    take = make(tmp_path)
    before = digest_files(tmp_path)
    with pytest.raises(error, match=match):
        personalize(PersonalizeRequest([str(take)], str(tmp_path / "m"), steps=2, base=str(tiny_model)))
    assert digest_files(tmp_path) == before and not (tmp_path / "m").exists()


def test_nan_and_static_points_are_refused(tmp_path, tiny_model):
    frames = make_clip(3, N_VERTICES, 4.0).vertices.copy()
    frames[50, 3, 0] = np.nan
    take = _take(tmp_path, vertices=frames)
    with pytest.raises(StageError, match="NaN"):
        personalize(PersonalizeRequest([str(take)], str(tmp_path / "m"), steps=2, base=str(tiny_model)))
    static = Usd.Stage.Open(str(take))
    attr = static.GetPrimAtPath("/Take/Face").GetAttribute("points")
    attr.Clear()
    attr.Set(frames[0])
    static.GetRootLayer().Export(str(tmp_path / "static.usda"))
    with pytest.raises(StageError, match="0 meshes with time-sampled points"):
        personalize(PersonalizeRequest([str(tmp_path / "static.usda")], str(tmp_path / "m"), steps=2,
                                       base=str(tiny_model)))
    with pytest.raises(StageError, match="time samples"):
        personalize(PersonalizeRequest([str(tmp_path / "static.usda")], str(tmp_path / "m"), prim="/Take/Face",
                                       steps=2, base=str(tiny_model)))
    assert not (tmp_path / "m").exists()


def test_cli_refusal_is_one_line(tmp_path, tiny_model):
    import subprocess
    import sys
    take = _take(tmp_path, seconds=2.0)
    run = subprocess.run([sys.executable, "-m", "difface_cli.main", "personalize", str(take), "--out",
                          str(tmp_path / "m"), "--model", str(tiny_model)], capture_output=True, text=True)
    assert run.returncode == 2 and run.stderr.startswith("difface: error: ") and "3 s" in run.stderr
    assert not (tmp_path / "m").exists()


def _head_track(seconds: float, fps: float = 30.0) -> np.ndarray:
    """[F, 3] a take's head motion: a nod, a turn and a tilt of a few degrees, each its own rhythm."""
    t = np.arange(int(round(seconds * fps))) / fps
    return np.radians(np.stack([4 * np.sin(2.1 * t), 6 * np.sin(0.9 * t + 1) + 3, 2 * np.cos(1.7 * t)], 1))


def _head_take(folder, *, seconds=4.0, name="headtake"):
    clip = make_clip(3, N_VERTICES, seconds, subject="new")
    sf.write(str(folder / f"{name}.wav"), clip.audio, clip.sample_rate)
    write_take(folder / f"{name}.usda", vertices=clip.vertices[: int(round(seconds * 30))], faces=tiny_faces(),
               tcps=30.0, audio=str(folder / f"{name}.wav"), rest=clip.template, head=_head_track(seconds))
    return folder / f"{name}.usda", clip.template


def test_a_take_reads_its_head_motion_in_the_models_axes(tmp_path):
    from difface_usd.stage.take import read_take

    take, template = _head_take(tmp_path)
    read = read_take(take, template=template, fps=30.0)
    assert read.head_prim == "/Take"
    np.testing.assert_allclose(read.head, _head_track(4.0), atol=1e-5)
    stage = Usd.Stage.Open(str(take))            # the mesh lies Z-up in its head: the same motion, its own axes
    UsdGeom.Xformable(stage.GetPrimAtPath("/Take/Face")).AddRotateXOp().Set(90.0)
    stage.GetRootLayer().Export(str(tmp_path / "zup.usda"))
    turned = read_take(tmp_path / "zup.usda", template=template, fps=30.0).head
    head_to_model = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])     # the head's +Z is the mesh's up
    np.testing.assert_allclose(turned, _head_track(4.0) @ head_to_model.T, atol=1e-5)
    broken = Usd.Stage.Open(str(take))              # a NaN quaternion: Gf would compose it as no turn
    broken.GetPrimAtPath("/Take").GetAttribute("xformOp:orient").Set(Gf.Quatf(float("nan"), 0, 0, 0), 5.0)
    broken.GetRootLayer().Export(str(tmp_path / "nan_head.usda"))
    with pytest.raises(StageError, match="xformOp:orient at time 5 holds NaN"):
        read_take(tmp_path / "nan_head.usda", template=template, fps=30.0)
    static = Usd.Stage.Open(str(take))
    static.GetPrimAtPath("/Take").GetAttribute("xformOp:orient").Clear()
    static.GetRootLayer().Export(str(tmp_path / "still.usda"))
    assert read_take(tmp_path / "still.usda", template=template, fps=30.0).head is None


def test_a_take_with_head_motion_fine_tunes_the_head_as_well(tmp_path, tiny_model):
    from difface_usd.engine.checkpoints import paths_for

    take, _ = _head_take(tmp_path)
    out = tmp_path / "both"
    summary = personalize(PersonalizeRequest([str(take)], str(out), name="nodder", steps=4, base=str(tiny_model),
                                             head_mode="full"))
    assert summary.parts == ("face", "head") and summary.takes[0]["head"] == "/Take" and summary.head_gain is None
    head = json.loads((out / "head.json").read_text())["training"]
    assert head["completed_steps"] == 4 and head["init"] == str(paths_for(tiny_model / "head")[0])
    assert (out / "head.safetensors").read_bytes() != (tiny_model / "head.safetensors").read_bytes()
    for which in ("generalised", "personalised"):
        figures = summary.validation[which]
        assert {"head_std_turn", "head_std_turn_gt", "head_mean_nod", "vertexErrorMm"} <= set(figures)
        assert figures["head_mean_turn_gt"] == pytest.approx(summary.validation["generalised"]["head_mean_turn_gt"])
    assert set(summary.val_loss) == {"face", "head"}


def test_head_only_keeps_the_base_face_and_needs_head_motion(tmp_path, tiny_model):
    take, _ = _head_take(tmp_path)
    out = tmp_path / "head_only"
    summary = personalize(PersonalizeRequest([str(take)], str(out), steps=3, base=str(tiny_model), parts=("head",),
                                             head_mode="full"))
    assert summary.parts == ("head",) and summary.style is None
    assert (out / "face.safetensors").read_bytes() == (tiny_model / "face.safetensors").read_bytes()
    assert "vertexErrorMm" not in summary.validation["personalised"]
    from difface_usd.personalize import model_folder_hint
    assert "difface:style" not in model_folder_hint(summary)

    still = _take(tmp_path)                       # no head motion: --part head is refused, nothing written
    before = digest_files(tmp_path)
    run = CliRunner().invoke(cli, ["personalize", str(still), "--out", str(tmp_path / "m"), "--part", "head",
                                   "--model", str(tiny_model)])
    assert isinstance(run.exception, StageError) and "no head motion" in str(run.exception)
    assert digest_files(tmp_path) == before and not (tmp_path / "m").exists()


def test_the_head_gain_gives_the_base_head_the_takes_spread(tmp_path, tiny_model):
    """``--head-mode gain`` (the default): the base head's weights, its normalisation's std scaled
    per axis so that on the takes' own audio (same seeds) it moves exactly as much as the takes
    do; a shot selecting the folder gets another request hash (the normalisation is in it)."""
    from difface_usd.engine.api import load_models, synthesize
    from difface_usd.personalize import GAIN_SAMPLES, _split
    from difface_usd.stage.take import read_take

    from difface_usd.engine.api import DEFAULT_MODEL_DIR

    take, template = _head_take(tmp_path, seconds=5.0)
    out = tmp_path / "gain"
    with pytest.raises(ModelError, match="times as much as the model's"):      # the tiny model's head hardly moves
        personalize(PersonalizeRequest([str(take)], str(tmp_path / "still"), base=str(tiny_model), parts=("head",)))
    mixed = tmp_path / "mixed"                                                  # the tiny face, the shipped head
    shutil.copytree(tiny_model, mixed)
    for name in ("head.safetensors", "head.json"):
        shutil.copyfile(DEFAULT_MODEL_DIR / name, mixed / name)
    tiny_model = mixed
    summary = personalize(PersonalizeRequest([str(take)], str(out), base=str(tiny_model), parts=("head",)))
    assert summary.head_mode == "gain" and len(summary.head_gain) == 3 and summary.val_loss == {"head": None}
    assert (out / "head.safetensors").read_bytes() == (tiny_model / "head.safetensors").read_bytes()
    config = json.loads((out / "head.json").read_text())
    base = json.loads((tiny_model / "head.json").read_text())
    np.testing.assert_allclose(config["normalisation"]["std"], np.array(base["normalisation"]["std"]) * summary.head_gain,
                               rtol=1e-4)
    assert config["personalisation"]["headMode"] == "gain"
    tuned, shipped = load_models(out), load_models(tiny_model)
    assert tuned.head.sampling_config != shipped.head.sampling_config
    train, _ = _split(read_take(take, template=shipped.face.template, fps=30.0), "actor", 0)
    spread = {}
    for name, models in (("base", shipped), ("tuned", tuned)):
        head = synthesize((train.audio, train.sample_rate), model=models, seed=0, samples=GAIN_SAMPLES, parts=("head",)).head
        n = min(head.shape[1], len(train.head))
        spread[name] = np.mean([np.var(h[:n], axis=0) for h in head], axis=0)
    recorded = np.var(train.head[:n], axis=0)
    np.testing.assert_allclose(spread["tuned"], recorded, rtol=1e-3)
    np.testing.assert_allclose(spread["tuned"], spread["base"] * np.square(summary.head_gain), rtol=1e-3)
    written = digest_files(out)                       # a rerun into its own folder (a farm retry): the same bits
    (out / "personalize.json").unlink()
    again = personalize(PersonalizeRequest([str(take)], str(out), base=str(tiny_model), parts=("head",)))
    assert again.head_gain == summary.head_gain and digest_files(out) == written
    with pytest.raises(ModelError, match="--head-mode 'wild'"):
        personalize(PersonalizeRequest([str(take)], str(tmp_path / "bad"), base=str(tiny_model), parts=("head",),
                                       head_mode="wild"))
    assert not (tmp_path / "bad").exists()
