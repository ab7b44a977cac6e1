"""The bad-input corpus: every kind of broken input a new user, a farm or a DCC hands difface.

Each case breaks a fresh, valid shot folder one way and runs the real command line in-process
(``difface_cli.main.main``: imports are paid once). The promise is checked exactly: exit code 2,
one ``difface: error:`` line naming the file, prim or flag at fault, no traceback, and no file in
the folder new or changed. Sampling is replaced by a tripwire: every case must fail before it.
"""
from __future__ import annotations

import json
import os
import re
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import pytest
import soundfile as sf
from pxr import Gf, Sdf, Vt

from difface_cli.main import main
from helpers_usd import N_VERTICES, digest_files, tiny_shot

FACE = "/Shot/Head/Face"


@dataclass
class Case:
    id: str
    breaks: Callable[[Path, Path], list]     # (shot folder, model) -> command line
    names: str                               # what the error line must name (regex, {d} = the folder)


# --- authoring helpers -------------------------------------------------------------------------

def _layer(folder: Path, name: str = "shot.usda") -> Sdf.Layer:
    return Sdf.Layer.FindOrOpen(str(folder / name))


def _author(folder: Path, prop: str, type_name, value, *, prim: str = FACE, name: str = "shot.usda",
            uniform: bool = True) -> None:
    layer = _layer(folder, name)
    spec = Sdf.CreatePrimInLayer(layer, prim)
    attr = layer.GetAttributeAtPath(spec.path.AppendProperty(prop)) or Sdf.AttributeSpec(
        spec, prop, type_name, Sdf.VariabilityUniform if uniform else Sdf.VariabilityVarying)
    attr.default = value
    layer.Save()


def _process(folder: Path, model: Path, *extra) -> list:
    return ["process", folder / "shot.usda", "--model", model, *extra]


def _rest(folder: Path) -> np.ndarray:
    layer = _layer(folder, "head.usda")          # held: a spec of a released layer is expired
    return np.asarray(layer.GetAttributeAtPath("/Head/Face.points").default, np.float32)


def _head_points(folder: Path, points: np.ndarray) -> None:
    _author(folder, "points", Sdf.ValueTypeNames.Point3fArray, Vt.Vec3fArray.FromNumpy(points.astype(np.float32)),
            prim="/Head/Face", name="head.usda", uniform=False)


def _edit(folder: Path, name: str = "fix", *, ranges=None, part=None, points=None, orient=None, prim=FACE) -> None:
    layer = _layer(folder)
    spec = Sdf.CreatePrimInLayer(layer, prim)
    spec.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=[f"DiffaceEditAPI:{name}"]))
    if ranges is not None:
        rng = Sdf.AttributeSpec(spec, f"difface:edit:{name}:ranges", Sdf.ValueTypeNames.Float2Array,
                                Sdf.VariabilityUniform)
        rng.default = Vt.Vec2fArray([Gf.Vec2f(*r) for r in ranges])
    if part is not None:
        Sdf.AttributeSpec(spec, f"difface:edit:{name}:part", Sdf.ValueTypeNames.Token,
                          Sdf.VariabilityUniform).default = part
    for prop, type_name, samples in (("points", Sdf.ValueTypeNames.Point3fArray, points),
                                     ("orient", Sdf.ValueTypeNames.Quatf, orient)):
        if samples:
            attr = Sdf.AttributeSpec(spec, f"difface:edit:{name}:{prop}", type_name)
            for time, value in samples.items():
                layer.SetTimeSample(attr.path, time, value)
    layer.Save()


def _model_copy(folder: Path, model: Path) -> Path:
    copy = folder / "model"
    shutil.copytree(model, copy)
    return copy


def _edit_config(folder: Path, model: Path, change: Callable[[dict], None]) -> list:
    copy = _model_copy(folder, model)
    config = json.loads((copy / "face.json").read_text())
    change(config)
    (copy / "face.json").write_text(json.dumps(config))
    return ["process", folder / "shot.usda", "--model", copy]


def _nan_weights(folder: Path, model: Path) -> list:
    from safetensors.numpy import load_file, save_file

    copy = _model_copy(folder, model)
    tensors = load_file(str(copy / "face.safetensors"))
    name = next(k for k in sorted(tensors) if k.startswith("model.") and tensors[k].dtype == np.float32)
    tensors[name] = np.full_like(tensors[name], np.nan)
    save_file(tensors, str(copy / "face.safetensors"))
    return ["process", folder / "shot.usda", "--model", copy]


def _broken_file(folder: Path, model: Path, name: str, data: bytes) -> list:
    copy = _model_copy(folder, model)
    (copy / name).write_bytes(data)
    return ["process", folder / "shot.usda", "--model", copy]


def _second_face(folder: Path) -> None:
    layer = _layer(folder)
    mesh = Sdf.PrimSpec(layer.GetPrimAtPath("/Shot/Head"), "Other", Sdf.SpecifierDef, "Mesh")
    mesh.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=["DiffaceFaceAPI"]))
    layer.Save()


def _wrong_type(folder: Path) -> None:
    layer = _layer(folder)
    cube = Sdf.PrimSpec(layer.GetPrimAtPath("/Shot"), "Box", Sdf.SpecifierDef, "Cube")
    cube.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=["DiffaceFaceAPI"]))
    layer.Save()


def _unconditional(folder: Path, *, start=None, end=None) -> None:
    _author(folder, "difface:conditioning", Sdf.ValueTypeNames.Token, "unconditional")
    layer = _layer(folder)
    if start is None:
        layer.ClearStartTimeCode()
        layer.ClearEndTimeCode()
    else:
        layer.startTimeCode, layer.endTimeCode = start, end
    layer.Save()


def _root_points(folder: Path) -> None:
    _author(folder, "points", Sdf.ValueTypeNames.Point3fArray, Vt.Vec3fArray.FromNumpy(_rest(folder)), uniform=False)


def _usdz(folder: Path) -> Path:
    from pxr import UsdUtils

    UsdUtils.CreateNewUsdzPackage(str(folder / "shot.usda"), str(folder / "shot.usdz"))
    return folder / "shot.usdz"


def _symlinked_output(folder: Path) -> None:
    elsewhere = folder.parent / f"{folder.name}-elsewhere"
    elsewhere.mkdir()
    os.symlink(elsewhere, folder / "link")
    _author(folder, "difface:outputLayer", Sdf.ValueTypeNames.Asset, Sdf.AssetPath("./link/r.usdc"))


def _audio(folder: Path, data: bytes) -> None:
    (folder / "line.wav").write_bytes(data)


def _audio_samples(folder: Path, samples: np.ndarray, subtype: str = "FLOAT") -> None:
    sf.write(str(folder / "line.wav"), samples, 16000, subtype=subtype)


def _animated_only(folder: Path) -> None:
    """A DCC export with time-sampled points and no untimed rest pose."""
    layer = _layer(folder, "head.usda")
    attr = layer.GetAttributeAtPath("/Head/Face.points")
    rest = attr.default
    attr.ClearDefaultValue()
    layer.SetTimeSample(attr.path, 1.0, rest)
    layer.Save()


def _with_nan(points: np.ndarray, value: float) -> np.ndarray:
    points = points.copy()
    points[3, 1] = value
    return points


def _bad_indices(folder: Path, indices) -> None:
    _author(folder, "faceVertexIndices", Sdf.ValueTypeNames.IntArray, Vt.IntArray(indices), prim="/Head/Face",
            name="head.usda", uniform=False)


def _do(*actions):
    """A breaker that runs ``actions`` (each ``f(folder)``) then processes the shot."""
    def breaker(folder, model):
        for action in actions:
            action(folder)
        return _process(folder, model)
    return breaker


def _flags(*flags):
    return lambda folder, model: _process(folder, model, *flags)


AUDIO = [
    Case("audio-missing", _do(lambda d: os.unlink(d / "line.wav")), r"{d}/line.wav: audio file not found"),
    Case("audio-zero-bytes", _do(lambda d: _audio(d, b"")), r"{d}/line.wav: audio file is empty"),
    Case("audio-garbage", _do(lambda d: _audio(d, b"RIFF\x00\x00garbage")), r"{d}/line.wav: cannot decode"),
    Case("audio-truncated-header", _do(lambda d: _audio(d, (d / "line.wav").read_bytes()[:30])), r"{d}/line.wav"),
    Case("audio-text-file", _do(lambda d: _audio(d, b"this is a transcript, not audio\n")), r"{d}/line.wav"),
    Case("audio-silent", _do(lambda d: _audio_samples(d, np.zeros(32000, np.float32))), r"{d}/line.wav.*silent"),
    Case("audio-too-short", _do(lambda d: _audio_samples(d, 0.3 * np.sin(np.arange(800) / 5.0).astype(np.float32))), r"{d}/line.wav.*too short"),
    Case("audio-nan-samples", _do(lambda d: _audio_samples(d, np.full(32000, np.nan, np.float32))),
         r"{d}/line.wav.*NaN"),
    Case("audio-is-a-folder", _do(lambda d: (os.unlink(d / "line.wav"), (d / "line.wav").mkdir())), r"{d}/line.wav"),
    Case("audio-empty-filepath", _do(lambda d: _author(d, "filePath", Sdf.ValueTypeNames.Asset, Sdf.AssetPath(""),
                                                       prim="/Shot/Audio")), r"/Shot/Audio: filePath is empty"),
    Case("audio-offset-past-end", _do(lambda d: _author(d, "mediaOffset", Sdf.ValueTypeNames.Double, 9.0,
                                                        prim="/Shot/Audio")), r"/Shot/Audio: mediaOffset 9"),
    Case("audio-offset-negative", _do(lambda d: _author(d, "mediaOffset", Sdf.ValueTypeNames.Double, -1.0,
                                                        prim="/Shot/Audio")), r"/Shot/Audio: mediaOffset -1"),
    Case("audio-offset-nan", _do(lambda d: _author(d, "mediaOffset", Sdf.ValueTypeNames.Double, float("nan"),
                                                   prim="/Shot/Audio")), r"/Shot/Audio: mediaOffset nan"),
    Case("audio-start-inf", _do(lambda d: _author(d, "startTime", Sdf.ValueTypeNames.TimeCode,
                                                  Sdf.TimeCode(float("inf")), prim="/Shot/Audio")),
         r"/Shot/Audio: startTime inf"),
    Case("audio-rel-to-missing-prim", _do(lambda d: _retarget_audio(d, "/Shot/Nowhere")),
         r"{FACE}: difface:audio targets /Shot/Nowhere, which does not exist"),
    Case("audio-rel-to-mesh", _do(lambda d: _retarget_audio(d, "/Shot/Head")),
         r"{FACE}: difface:audio targets /Shot/Head, a Xform"),
]


def _retarget_audio(folder: Path, target: str) -> None:
    layer = _layer(folder)
    layer.GetRelationshipAtPath(f"{FACE}.difface:audio").targetPathList.explicitItems = [Sdf.Path(target)]
    layer.Save()


def _drop_reference(folder: Path) -> None:
    layer = _layer(folder)
    layer.GetPrimAtPath("/Shot/Head").referenceList.ClearEdits()
    layer.Save()


def _nan_tcps(folder: Path) -> None:
    layer = _layer(folder)
    layer.timeCodesPerSecond = float("nan")
    layer.Save()


STAGES = [
    Case("stage-missing", lambda d, m: ["process", d / "nope.usda", "--model", m], r"{d}/nope.usda: stage file not found"),
    Case("stage-syntax-error", _do(lambda d: (d / "shot.usda").write_text('#usda 1.0\ndef Xform "Shot" {\n  nope\n')),
         r"{d}/shot.usda: cannot open stage"),
    Case("stage-zero-bytes", _do(lambda d: (d / "shot.usda").write_bytes(b"")), r"{d}/shot.usda: cannot open stage"),
    Case("stage-text-as-usdc", lambda d, m: ((d / "shot.usdc").write_text("not a crate"), ["process", d / "shot.usdc"])[1],
         r"{d}/shot.usdc: cannot open stage"),
    Case("stage-no-difface-prims", _do(_drop_reference), r"{d}/shot.usda: no prim has DiffaceFaceAPI"),
    Case("stage-referenced-asset-missing", _do(lambda d: os.unlink(d / "head.usda")), r"{d}/shot.usda: no prim has"),
    Case("stage-api-on-cube", _do(_wrong_type), r"/Shot/Box: DiffaceFaceAPI is applied to a Cube"),
    Case("stage-two-faces-one-head", _do(_second_face), r"/Shot/Head: 2 DiffaceFaceAPI meshes"),
    Case("stage-prim-missing", _flags("--prim", "/Shot/Nope"), r"/Shot/Nope: no such prim"),
    Case("stage-prim-without-api", _flags("--prim", "/Shot/Audio"), r"/Shot/Audio: has neither"),
    Case("stage-unconditional-no-range", _do(lambda d: _unconditional(d)), r"{d}/shot.usda: {FACE} has no audio"),
    Case("stage-unconditional-end-before-start", _do(lambda d: _unconditional(d, start=50, end=10)),
         r"{d}/shot.usda: endTimeCode 10 lies before startTimeCode 50"),
    Case("stage-tcps-nan", _do(_nan_tcps),
         r"{d}/shot.usda: timeCodesPerSecond: the frame rate must be a finite number, got nan"),
]

MESHES = [
    Case("mesh-vertex-count", lambda d, m: _process(tiny_shot(d, n_vertices=30).parent, m),
         r"{FACE}: mesh has 30 points"),
    Case("mesh-nan-rest", _do(lambda d: _head_points(d, _with_nan(_rest(d), np.nan))),
         r"{FACE}.points: the rest pose .* NaN"),
    Case("mesh-inf-rest", _do(lambda d: _head_points(d, _with_nan(_rest(d), np.inf))), r"{FACE}.points: the rest pose"),
    Case("mesh-rest-only-animated", _do(_animated_only), r"{FACE}: mesh has no rest pose"),
    Case("mesh-indices-out-of-range", _do(lambda d: _bad_indices(d, [0, 1, 400] * (N_VERTICES - 2))),
         r"{FACE}: faceVertexIndices reach outside"),
    Case("mesh-counts-mismatch", _do(lambda d: _bad_indices(d, [0, 1, 2, 3])), r"{FACE}: faceVertexCounts sum"),
    Case("mesh-no-rest-pose", _do(lambda d: _head_points(d, np.zeros((0, 3)))), r"{FACE}: mesh has no rest pose"),
    Case("head-pivot-nan", _do(lambda d: _author(d, "difface:pivot", Sdf.ValueTypeNames.Point3f,
                                                 Gf.Vec3f(0, float("nan"), 0), prim="/Shot/Head")),
         r"/Shot/Head.difface:pivot: the pivot"),
]


def _setting(prop, type_name, value):
    return _do(lambda d: _author(d, prop, type_name, value))


F, I, T = Sdf.ValueTypeNames.Float, Sdf.ValueTypeNames.Int, Sdf.ValueTypeNames.Token
SETTINGS = [
    Case("guidance-nan", _setting("difface:guidanceScale", F, float("nan")), r"{FACE}.difface:guidanceScale: .*finite"),
    Case("guidance-inf", _setting("difface:guidanceScale", F, float("inf")), r"{FACE}.difface:guidanceScale: .*finite"),
    Case("guidance-huge", _setting("difface:guidanceScale", F, 1e9), r"{FACE}.difface:guidanceScale: .*between"),
    Case("samples-zero", _setting("difface:samples", I, 0), r"{FACE}.difface:samples: .*between 1 and"),
    Case("samples-huge", _setting("difface:samples", I, 100000), r"{FACE}.difface:samples"),
    Case("steps-negative", _setting("difface:steps", I, -3), r"{FACE}.difface:steps"),
    Case("steps-huge", _setting("difface:steps", I, 10**6), r"{FACE}.difface:steps"),
    Case("steps-beyond-model", _setting("difface:steps", I, 500), r"steps=500 outside 1..50 for .*face.safetensors"),
    Case("seed-negative", _setting("difface:seed", I, -1), r"{FACE}.difface:seed"),
    Case("sampler-unknown-token", _setting("difface:sampler", T, "euler"), r"{FACE}.difface:sampler: 'euler' is not"),
    Case("conditioning-unknown-token", _setting("difface:conditioning", T, "telepathy"),
         r"{FACE}.difface:conditioning: 'telepathy' is not one of the allowed tokens audio, unconditional"),
    Case("style-unknown", _setting("difface:style", Sdf.ValueTypeNames.String, "nobody"),
         r"style 'nobody' not in .*face.safetensors"),
    Case("model-asset-missing", lambda d, m: (_author(d, "difface:model", Sdf.ValueTypeNames.Asset, Sdf.AssetPath("./gone")),
                                              ["process", d / "shot.usda"])[1],
         r"{d}/gone: model not found"),
    Case("guidance-wrong-type", _setting("difface:guidanceScale", Sdf.ValueTypeNames.String, "loud"),
         r"{FACE}.difface:guidanceScale"),
]

CHECKPOINTS = [
    Case("model-folder-empty", lambda d, m: ((d / "empty").mkdir(), ["process", d / "shot.usda", "--model", d / "empty"])[1],
         r"no model in {d}/empty"),
    Case("model-config-garbage", lambda d, m: _broken_file(d, m, "face.json", b"{not json"), r"{d}/model/face.json"),
    Case("model-weights-garbage", lambda d, m: _broken_file(d, m, "face.safetensors", b"\x10\x00\x00\x00garbage"),
         r"{d}/model/face.safetensors"),
    Case("model-weights-zero-bytes", lambda d, m: _broken_file(d, m, "face.safetensors", b""), r"{d}/model/face.safetensors"),
    Case("model-shape-mismatch", lambda d, m: _edit_config(d, m, lambda c: c["architecture"].update(channels=[8, 16])),
         r"{d}/model/face.safetensors: tensor model\.\S+ has shape \(.*\), the architecture in face.json expects"),
    Case("model-config-no-diffusion", lambda d, m: _edit_config(d, m, lambda c: c.pop("diffusion")),
         r"{d}/model/face.json: config lacks diffusion"),
    Case("model-wrong-format", lambda d, m: _edit_config(d, m, lambda c: c.update(format="other")),
         r"{d}/model/face.safetensors is not a difface-model"),
    Case("model-nan-weights", _nan_weights, r"{d}/model/face.safetensors: tensor .* NaN"),
    Case("model-flag-missing-path", lambda d, m: ["process", d / "shot.usda", "--model", d / "nowhere"],
         r"'--model'.*{d}/nowhere"),
]

EDITS = [
    Case("edit-range-nan", _do(lambda d: _edit(d, ranges=[(float("nan"), 10)])),
         r"{FACE}.difface:edit:fix:ranges: range \(nan, 10"),
    Case("edit-range-inf", _do(lambda d: _edit(d, ranges=[(1, float("inf"))])), r"{FACE}.difface:edit:fix:ranges"),
    Case("edit-range-reversed", _do(lambda d: _edit(d, ranges=[(20, 10)])), r"{FACE}.difface:edit:fix:ranges: .*ends before"),
    Case("edit-range-outside-shot", _do(lambda d: _edit(d, ranges=[(500, 600)])),
         r"{FACE}.difface:edit:fix:ranges: .*outside the shot"),
    Case("edit-part-unknown-token", _do(lambda d: _edit(d, part="elbow")),
         r"{FACE}.difface:edit:fix:part: 'elbow' is not one of the allowed tokens face, head, both"),
    Case("edit-keyframe-outside-shot", _do(lambda d: _edit(d, points={5000: Vt.Vec3fArray.FromNumpy(_rest(d))})),
         r"{FACE}.difface:edit:fix:points: keyframe at time 5000 is outside"),
    Case("edit-keyframe-between-frames", _do(lambda d: _edit(d, points={10.5: Vt.Vec3fArray.FromNumpy(_rest(d))})),
         r"{FACE}.difface:edit:fix:points: keyframe at time 10.5"),
    Case("edit-keyframe-point-count", _do(lambda d: _edit(d, points={10: Vt.Vec3fArray.FromNumpy(_rest(d)[:5])})),
         r"{FACE}.difface:edit:fix:points: keyframe at time 10 has 5 points"),
    Case("edit-keyframe-nan", _do(lambda d: _edit(d, points={10: Vt.Vec3fArray.FromNumpy(_with_nan(_rest(d), np.nan))})),
         r"{FACE}.difface:edit:fix:points: the keyframe at time 10 holds 1 NaN"),
    Case("edit-orient-zero", _do(lambda d: _edit(d, prim="/Shot/Head", orient={10: Gf.Quatf(0, 0, 0, 0)})),
         r"/Shot/Head.difface:edit:fix:orient: keyframe at time 10 is the zero quaternion"),
    Case("edit-orient-nan", _do(lambda d: _edit(d, prim="/Shot/Head", orient={10: Gf.Quatf(float("nan"), 0, 0, 0)})),
         r"/Shot/Head.difface:edit:fix:orient: the keyframe at time 10"),
]

OUTPUTS = [
    Case("output-foreign-usdc", lambda d, m: ((d / "notes.usdc").write_text("notes"), _process(d, m, "-o", d / "notes.usdc"))[1],
         r"{d}/notes.usdc: exists and is not a difface result layer"),
    Case("output-wrong-suffix", _flags("-o", "result.txt"), r"result.txt: result layers must be"),
    Case("output-missing-folder", lambda d, m: _process(d, m, "-o", d / "nowhere" / "r.usdc"),
         r"{d}/nowhere/r.usdc: folder {d}/nowhere does not exist"),
    Case("output-is-the-shot", lambda d, m: _process(d, m, "-o", d / "shot.usda"),
         r"{d}/shot.usda: is a source layer"),
    Case("output-is-the-asset", lambda d, m: _process(d, m, "-o", d / "head.usda"), r"{d}/head.usda: is a source layer"),
    Case("output-is-a-folder", lambda d, m: ((d / "dir.usdc").mkdir(), _process(d, m, "-o", d / "dir.usdc"))[1],
         r"{d}/dir.usdc' is a directory"),
    Case("output-layer-escapes-shot", _setting("difface:outputLayer", Sdf.ValueTypeNames.Asset,
                                               Sdf.AssetPath("../../../../../../../../etc/x.usdc")),
         r"{FACE}.difface:outputLayer: /etc/x.usdc lies outside the shot's folder"),
    Case("output-layer-via-symlink", _do(_symlinked_output), r"{FACE}.difface:outputLayer: .*link/r.usdc lies outside"),
    Case("output-layer-bad-suffix", _setting("difface:outputLayer", Sdf.ValueTypeNames.Asset, Sdf.AssetPath("./r.txt")),
         r"{d}/r.txt: result layers must be"),
    Case("attach-to-foreign-layer", lambda d, m: ((d / "other.usda").write_text("#usda 1.0\n"),
                                                  _process(d, m, "--attach-to", d / "other.usda"))[1],
         r"{d}/other.usda: not a layer of"),
    Case("attach-over-root-opinion", lambda d, m: (_root_points(d), _process(d, m, "--attach"))[1],
         r"{FACE}.points in {d}/shot.usda: authored above"),
    Case("attach-into-usdz", lambda d, m: ["process", _usdz(d), "--model", m, "--attach"], r"{d}/shot.usdz.*usdz"),
]

FLAGS = [
    Case("flag-guidance-nan", _flags("--guidance", "nan"), r"--guidance: the guidance scale must be a finite number"),
    Case("flag-guidance-inf", _flags("--guidance", "inf"), r"--guidance: .*finite"),
    Case("flag-guidance-negative", _flags("--guidance", "-1"), r"--guidance: .*between 0 and"),
    Case("flag-seed-negative", _flags("--seed", "-5"), r"--seed: .*between 0 and"),
    Case("flag-seed-huge", _flags("--seed", str(2**70)), r"--seed: "),
    Case("flag-samples-zero", _flags("--samples", "0"), r"'--samples': 0 is not in the range"),
    Case("flag-samples-huge", _flags("--samples", "65"), r"--samples: .*between 1 and 64"),
    Case("flag-steps-zero", _flags("--steps", "0"), r"'--steps': 0 is not in the range"),
    Case("flag-steps-text", _flags("--steps", "many"), r"'--steps': 'many' is not a valid integer"),
    Case("flag-sampler-unknown", _flags("--sampler", "euler"), r"'--sampler': 'euler' is not one of"),
    Case("flag-unknown-option", _flags("--bogus"), r"No such option '--bogus'"),
    Case("train-lr-nan", lambda d, m: ["train", "face", "--data", d, "--out", d / "run", "--lr", "nan"],
         r"'--lr': 'nan' is not a finite number"),
    Case("train-dropout-above-one", lambda d, m: ["train", "face", "--data", d, "--out", d / "run",
                                                  "--audio-dropout", "1.5"], r"'--audio-dropout': 1.5 is not in the range"),
    Case("eval-guidance-inf", lambda d, m: ["eval", "--data", d, "--guidance", "inf"],
         r"'--guidance': 'inf' is not a finite number"),
    Case("eval-sweep-nan", lambda d, m: ["eval", "--data", d, "--guidance-sweep", "0,nan"], r"--guidance-sweep"),
    Case("synth-zero-byte-audio", lambda d, m: (_audio(d, b""), ["synth", d / "line.wav", "-o", d / "new.usda"])[1],
         r"{d}/line.wav: cannot decode audio"),
    Case("synth-start-nan", lambda d, m: ["synth", d / "line.wav", "-o", d / "new.usda", "--start", "nan"],
         r"'--start': 'nan' is not a finite number"),
    Case("synth-bad-suffix", lambda d, m: ["synth", d / "line.wav", "-o", d / "new.txt"], r"{d}/new.txt: the shot must be"),
    Case("synth-guidance-nan", lambda d, m: ["synth", d / "line.wav", "-o", d / "new.usda", "--guidance", "nan"],
         r"--guidance: .*finite"),
    Case("synth-existing-shot", lambda d, m: ["synth", d / "line.wav", "-o", d / "shot.usda"],
         r"{d}/shot.usda: exists \(use --force"),
]

CORPUS = AUDIO + STAGES + MESHES + SETTINGS + CHECKPOINTS + EDITS + OUTPUTS + FLAGS


def test_the_corpus_is_big_and_covers_every_kind():
    assert len(CORPUS) >= 60 and len({c.id for c in CORPUS}) == len(CORPUS)
    assert all(len(kind) >= 8 for kind in (AUDIO, STAGES, MESHES, SETTINGS, CHECKPOINTS, EDITS, OUTPUTS, FLAGS))


@pytest.fixture
def no_sampling(monkeypatch):
    """Any case that reaches the sampler has failed too late: trip loudly."""
    import difface_usd.engine.api as api

    def tripwire(*args, **kwargs):
        raise AssertionError("sampling started: the bad input was not caught before it")

    monkeypatch.setattr(api, "sample_many", tripwire)     # every synthesis samples through it


@pytest.mark.parametrize("case", CORPUS, ids=[c.id for c in CORPUS])
def test_bad_input_ends_with_one_clear_error_and_nothing_written(case, tmp_path, tiny_model, no_sampling,
                                                                monkeypatch, capfd):
    folder = tmp_path / "shot"
    tiny_shot(folder, seconds=1.0)
    args = case.breaks(folder, tiny_model)
    before = digest_files(tmp_path)
    capfd.readouterr()
    monkeypatch.setattr(sys, "argv", ["difface", *map(str, args)])
    monkeypatch.chdir(folder)
    with pytest.raises(SystemExit) as exited:
        main()
    out, err = capfd.readouterr()
    lines = [line for line in (out + err).splitlines() if line.startswith("difface: error:")]
    assert exited.value.code == 2, out + err
    assert len(lines) == 1, out + err
    assert "Traceback" not in out + err
    pattern = case.names.replace("{d}", str(folder)).replace("{FACE}", FACE)
    assert re.search(pattern, lines[0]), lines[0]
    assert digest_files(tmp_path) == before
