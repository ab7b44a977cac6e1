"""``difface train`` on a small corpus-format folder, then ``synthesize`` from what it wrote."""
import json

import numpy as np
import pytest
from click.testing import CliRunner

from difface_cli.main import cli
from difface_usd.assets.arkit import ARKIT_INDEX, ARKIT_NAMES
from difface_usd.corpus.format import FORMAT, FORMAT_VERSION, write_clip_audio, write_clip_motion, write_manifest
from helpers_engine import make_clip


@pytest.fixture
def corpus(tmp_path):
    root = tmp_path / "corpus"
    (root / "audio").mkdir(parents=True)
    (root / "motion").mkdir()
    entries = []
    for i, split in enumerate(["train", "train", "val"]):
        clip = make_clip(i, seconds=1.5)
        weights = np.zeros((clip.n_frames, len(ARKIT_NAMES)), np.float32)
        weights[:, ARKIT_INDEX["jawOpen"]] = (clip.vertices[:, 0, 1] - clip.template[0, 1]) / -0.01
        cid = f"c{i}"
        write_clip_audio(root / "audio" / f"{cid}.wav", clip.audio)
        write_clip_motion(root / "motion" / f"{cid}.npz", weights, clip.head, [("m", 0.2, 0.3)], 30.0)
        entries.append({"id": cid, "actor": "a", "split": split, "audio": f"audio/{cid}.wav",
                        "motion": f"motion/{cid}.npz", "text": "", "sentence": i, "voice": "v",
                        "augmentation": None})
    write_manifest(root, {"format": FORMAT, "format_version": FORMAT_VERSION, "fps": 30.0, "clips": entries})
    return root


def _train(*args):
    result = CliRunner().invoke(cli, ["train", *args, "--json"], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return json.loads(result.output.strip().splitlines()[-1])


def test_train_both_parts_then_synthesize(corpus, tmp_path):
    out = tmp_path / "models"
    common = ["--data", str(corpus), "--out", str(out), "--encoder", "logmel", "--channels", "16,16",
              "--batch-size", "2", "--val-every", "1", "--sampler", "ddim", "--sample-steps", "4", "--threads", "1"]
    face = _train("face", "--steps", "2", *common)
    head = _train("head", "--steps", "2", "--window", "32", *common)
    assert face["steps"] == 2 and face["val_loss"] is not None and head["steps"] == 2
    resumed = _train("head", "--steps", "3", "--window", "32", *common)     # continues from step 2
    assert resumed["steps"] == 3
    from difface_usd.assets import default_head
    from difface_usd.engine.api import synthesize

    wav = corpus / "audio" / "c2.wav"
    s = synthesize(wav, model=out, samples=2)
    assert s.face.shape == (2, 45, len(default_head().points), 3) and s.head.shape == (2, 45, 3)
    assert s.provenance["parts"]["face"]["steps"] == 4


def test_new_style_without_init_is_refused(corpus, tmp_path):
    result = CliRunner().invoke(cli, ["train", "face", "--data", str(corpus), "--out", str(tmp_path),
                                      "--new-style", "x"])
    assert result.exit_code != 0 and "--init" in result.output
