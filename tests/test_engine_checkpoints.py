"""Checkpoints: safetensors + JSON round trip, clear errors, atomic writes."""
import json
import os

import pytest
import torch

from difface_usd.engine import api
from difface_usd.engine.checkpoints import FORMAT_VERSION, UPGRADES, load_model, paths_for, save_model
from difface_usd.errors import ModelError, OutputError
from helpers_engine import random_face_model


def _save(tmp_path, **kw):
    m = random_face_model(n_styles=2, **kw)
    save_model(tmp_path / "face", m, {"part": "face", "fps": 30.0}, {"template": torch.zeros(20, 3)})
    return m


def test_round_trip_gives_identical_outputs(tmp_path):
    m = _save(tmp_path)
    loaded, config, extra = load_model(tmp_path / "face.safetensors")
    assert config["architecture"] == m.architecture() and config["fps"] == 30.0
    assert torch.equal(extra["template"], torch.zeros(20, 3))
    x = torch.randn(1, 33, 60)
    cond = m.condition(torch.randn(1, 33, 80), 33)
    with torch.no_grad():
        assert torch.equal(m(x, torch.tensor([9]), cond, torch.tensor([1])),
                           loaded(x, torch.tensor([9]), cond, torch.tensor([1])))


def test_files_are_safetensors_and_json_not_pickles(tmp_path):
    _save(tmp_path)
    st, js = paths_for(tmp_path / "face")
    header_len = int.from_bytes(st.read_bytes()[:8], "little")
    json.loads(st.read_bytes()[8:8 + header_len])   # a safetensors header is JSON
    assert json.loads(js.read_text())["format"] == "difface-model"
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]
    umask = os.umask(0)
    os.umask(umask)
    assert st.stat().st_mode & 0o777 == 0o666 & ~umask    # not mkstemp's private 0600


def test_missing_and_corrupt_files_name_the_path(tmp_path):
    with pytest.raises(ModelError, match="nothere.safetensors"):
        load_model(tmp_path / "nothere")
    _save(tmp_path)
    st = tmp_path / "face.safetensors"
    st.write_bytes(b"garbage" * 10)
    with pytest.raises(ModelError, match=str(st)):
        load_model(st)


def test_architecture_mismatch_is_a_model_error(tmp_path):
    _save(tmp_path)
    js = tmp_path / "face.json"
    cfg = json.loads(js.read_text())
    cfg["architecture"]["n_vertices"] = 21
    js.write_text(json.dumps(cfg))
    with pytest.raises(ModelError, match="face.safetensors"):
        load_model(tmp_path / "face")


def test_unwritable_destination_is_an_output_error(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(OutputError, match="file"):
        save_model(blocker / "face", random_face_model(), {"part": "face"})


def test_default_models_missing_names_the_folder(tmp_path, monkeypatch):
    monkeypatch.setattr(api, "DEFAULT_MODEL_DIR", tmp_path / "models")
    with pytest.raises(ModelError, match=str(tmp_path / "models")):
        api.load_models(None)


def _full_config():
    return {"part": "face", "fps": 30.0, "diffusion": {"n_steps": 50, "schedule": "linear", "prediction": "x0"},
            "defaults": {"sampler": "ddim", "steps": 10, "guidance": 0.5}}


def _rewrite(tmp_path, change):
    js = tmp_path / "face.json"
    cfg = json.loads(js.read_text())
    change(cfg)
    js.write_text(json.dumps(cfg))


def test_a_version_1_checkpoint_loads_through_the_upgrade_hook(tmp_path):
    m = random_face_model()
    save_model(tmp_path / "face", m, _full_config(), {"template": torch.zeros(20, 3)})

    def as_v1(cfg):   # what version 1 wrote: the vertex count twice
        cfg["format_version"] = 1
        cfg["n_vertices"] = cfg["architecture"]["n_vertices"]

    _rewrite(tmp_path, as_v1)
    assert FORMAT_VERSION == 2 and 1 in UPGRADES
    loaded, config, _ = load_model(tmp_path / "face")
    assert config["format_version"] == FORMAT_VERSION and "n_vertices" not in config
    assert config["architecture"] == m.architecture()
    for (k, a), (_, b) in zip(m.state_dict().items(), loaded.state_dict().items()):
        assert a.numpy().tobytes() == b.numpy().tobytes(), k
    _rewrite(tmp_path, lambda cfg: cfg.update(n_vertices=21))
    with pytest.raises(ModelError, match="n_vertices 21 disagrees"):
        load_model(tmp_path / "face")


@pytest.mark.parametrize("change, message", [
    (lambda c: c.update(format_version=FORMAT_VERSION + 1), "version 1 to"),
    (lambda c: c.update(format="something-else"), "not a difface-model"),
    (lambda c: c["diffusion"].update(schedule="cosine"), "'cosine' predicting 'x0' is not supported"),
    (lambda c: c["diffusion"].update(prediction="epsilon"), "predicting 'epsilon' is not supported"),
    (lambda c: c["diffusion"].update(n_steps=0), "n_steps must be"),
    (lambda c: c["defaults"].update(sampler="euler"), "defaults.sampler 'euler'"),
    (lambda c: c["defaults"].update(steps=51), "defaults.steps 51 outside 1..50"),
    (lambda c: c["defaults"].update(guidance=float("nan")), "defaults.guidance"),
    (lambda c: c.update(part="head"), "part 'head' but a face architecture"),
    (lambda c: c.update(fps=0), "fps must be"),
    (lambda c: c.update(audio_encoder={"name": "whisper-tiny.en", "config": {"window_s": float("nan"), "hop_s": 6.0}}),
     "need 0 < hop_s"),
    (lambda c: c.update(audio_encoder={"name": "whisper-tiny.en", "config": {"window_s": 8.0, "hop_s": 9.0}}),
     "need 0 < hop_s"),
    (lambda c: c.update(audio_encoder={"name": "whisper-tiny.en", "config": {"window_s": "eight"}}), "audio_encoder"),
    (lambda c: c.update(audio_encoder={"name": "telepathy"}), "unknown audio encoder"),
])
def test_unsupported_settings_are_refused_naming_the_file(tmp_path, change, message):
    save_model(tmp_path / "face", random_face_model(), _full_config(), {"template": torch.zeros(20, 3)})
    load_model(tmp_path / "face")   # as written: accepted
    _rewrite(tmp_path, change)
    with pytest.raises(ModelError, match="face.safetensors") as err:
        load_model(tmp_path / "face")
    assert message in str(err.value)


def test_the_engine_default_models_are_the_shipped_ones():
    from difface_usd.shipped import SHIPPED_MODELS

    assert api.DEFAULT_MODEL_DIR == SHIPPED_MODELS   # one folder; the stage side reads it without torch
