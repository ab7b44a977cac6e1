"""The shipped default models: found with no model argument, compact, and lip motion that follows speech.

The demo line (festival CMU SLT saying a sentence from outside the corpus' sentence pools) comes
with its phone timings, so the checks compare the generated mouth with what was said.
"""
import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

import difface_usd
from difface_usd import metrics
from difface_usd.assets import default_head

DATA = Path(difface_usd.__file__).parent / "data"
MODELS = DATA / "models"
LINE = DATA / "demo" / "line.wav"
OPEN_VOWELS = {"aa", "ae", "ah", "ao", "aw", "ay"}


@pytest.fixture(scope="module")
def takes():
    return difface_usd.synthesize(str(LINE), seed=0, samples=2, sampler="ddim", steps=25, guidance=1.0)


def test_models_are_safetensors_within_20_mb():
    for part in ("face", "head"):
        st = MODELS / f"{part}.safetensors"
        assert st.stat().st_size <= 20 * 2**20
        config = json.loads((MODELS / f"{part}.json").read_text())
        assert config["part"] == part and config["fps"] == 30.0


def test_face_model_is_built_on_the_default_head():
    from difface_usd.engine.checkpoints import sha256_array

    face = json.loads((MODELS / "face.json").read_text())
    # s = 0.8, not the paper's 0.5: on the unseen voice at DDPM-500, 0.5 under-opens vowels (model card)
    assert face["defaults"] == {"sampler": "ddpm", "steps": 500, "guidance": 0.8}
    points = default_head().points
    assert face["architecture"]["n_vertices"] == len(points)
    assert face["template_sha256"] == sha256_array(points)


def test_shipped_checkpoints_load_bit_identically():
    """Through the format upgrade (if the JSON is older): every tensor as stored, the config as
    stored but for what the upgrade changes."""
    from safetensors.torch import load_file

    from difface_usd.engine.checkpoints import FORMAT_VERSION, MODEL_PREFIX, load_model

    for part in ("face", "head"):
        stored = load_file(MODELS / f"{part}.safetensors")
        on_disk = json.loads((MODELS / f"{part}.json").read_text())
        model, config, extra = load_model(MODELS / part)
        loaded = {**{MODEL_PREFIX + k: v for k, v in model.state_dict().items()}, **extra}
        assert loaded.keys() == stored.keys()
        for name, tensor in stored.items():
            assert loaded[name].dtype == tensor.dtype, name
            assert loaded[name].contiguous().numpy().tobytes() == tensor.numpy().tobytes(), name
        assert config["format_version"] == FORMAT_VERSION
        upgraded = {k for k in on_disk if on_disk[k] != config.get(k, object())}
        assert upgraded <= {"format_version", "n_vertices"}


def test_default_synthesis_uses_the_shipped_models(takes):
    for part in ("face", "head"):
        digest = hashlib.sha256((MODELS / f"{part}.safetensors").read_bytes()).hexdigest()
        assert digest in json.dumps(takes.provenance["parts"][part])
    head = default_head()
    n = round(5.67 * 30)
    assert takes.face.shape == (2, n, len(head.points), 3) and takes.face.dtype == np.float32
    assert takes.head.shape == (2, n, 3)
    assert not np.array_equal(takes.face[0], takes.face[1])      # two different takes


def test_lips_close_on_bilabials_and_open_on_vowels(takes):
    head = default_head()
    phones = json.loads(LINE.with_suffix(".json").read_text())["phonemes"]
    up, lo = head.regions["lip_upper_mid"], head.regions["lip_lower_mid"]
    for face in takes.face:
        assert metrics.bilabial_closure_rate(face, up, lo, phones, takes.fps) >= 0.8
        aperture = metrics.lip_aperture(face, up, lo)
        mid = lambda labels: [aperture[min(len(aperture) - 1, int((s + e) / 2 * takes.fps))]
                              for lab, s, e in phones if lab.lower().rstrip("012") in labels]
        assert np.median(mid(OPEN_VOWELS)) > 2 * np.median(mid({"p", "b", "m"}))


def test_head_looks_at_the_camera_on_the_demo_line():
    """Issue 13: the first shipped head model turned every demo take 7-9 degrees to one side (it was
    trained on 19-frame windows). At the head model's defaults each take's mean turn is now within
    2 degrees of straight ahead, and the model samples long lines in windows."""
    config = json.loads((MODELS / "head.json").read_text())
    assert config["training"]["window"] == 288 and config["defaults"]["window"] == 288
    takes = difface_usd.synthesize(str(LINE), seed=0, samples=3, parts=("head",))
    turn = np.degrees(takes.head[..., 1]).mean(axis=1)
    assert np.all(np.abs(turn) < 2.0), turn
