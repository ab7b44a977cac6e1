"""`difface eval` end to end: tiny face and head models trained by our own code, scored on an HDTF-layout
folder written from the fabricated engine dataset."""
import json
import math
import pickle
import subprocess
import sys

import numpy as np
import pytest
import soundfile as sf
from click.testing import CliRunner

from helpers_engine import make_dataset

N_VERTICES = 40


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    from difface_usd.datasets import open_dataset
    from difface_usd.engine.training import TrainConfig, train

    root = tmp_path_factory.mktemp("hdtf")
    (root / "metrical_tracker_dict").mkdir()
    (root / "wav").mkdir()
    clips = make_dataset(n_clips=4, n_vertices=N_VERTICES, seconds=2.0)
    templates = {}
    for clip in clips:
        sf.write(root / "wav" / f"{clip.id}.wav", clip.audio, clip.sample_rate, subtype="FLOAT")
        with open(root / "metrical_tracker_dict" / f"{clip.id}.pkl", "wb") as fh:
            pickle.dump({"global_pose": clip.head.astype(np.float64),
                         "vertice": clip.vertices.reshape(len(clip.vertices), -1)}, fh)
        templates[clip.id] = clip.template
    with open(root / "templates.pkl", "wb") as fh:
        pickle.dump(templates, fh)
    # the fabricated mouth: vertices 0..19 drop when the jaw opens; 20..39 stay
    regions = root / "regions.json"
    regions.write_text(json.dumps({"lips": list(range(40)), "lip_upper_mid": [30, 31], "lip_lower_mid": [0, 1]}))
    models = tmp_path_factory.mktemp("models")
    dataset = list(open_dataset(root))
    for part in ("face", "head"):
        train(dataset, models, TrainConfig(part=part, steps=20, batch_size=4, encoder="logmel",
                                           diffusion_steps=50, sample_steps=10, val_every=1000,
                                           save_every=1000, window=30 if part == "face" else 48),
              progress=False)
    return root, models, regions


def run_eval(*args):
    from difface_cli.main import cli

    result = CliRunner().invoke(cli, ["eval", *map(str, args)], catch_exceptions=False)
    assert result.exit_code == 0, result.output
    return json.loads(result.output)


def test_eval_json_reports_every_metric(trained):
    root, models, regions = trained
    out = run_eval("--model", models, "--data", root, "--split", "all", "--samples", 2, "--steps", 5,
                   "--sampler", "ddim", "--regions", regions, "--json")
    (run,) = out["runs"]
    assert run["n_clips"] == 4 and len(run["clips"]) == 4
    summary = run["summary"]
    assert {"lip_sync_mm", "lve_mm", "div_l_mm", "ba", "ba_gt", "div_h_deg"} <= set(summary)
    assert all(math.isfinite(v) for v in summary.values())
    assert summary["lve_mm"] > 0 and summary["div_l_mm"] > 0 and 0 <= summary["ba"] <= 1
    again = run_eval("--model", models, "--data", root, "--split", "all", "--samples", 2, "--steps", 5,
                     "--sampler", "ddim", "--regions", regions, "--json")
    assert again == out                                                  # same seeds, same numbers


def test_guidance_sweep_and_table(trained):
    root, models, regions = trained
    out = run_eval("--model", models, "--data", root, "--split", "all", "--steps", 4, "--sampler", "ddim",
                   "--regions", regions, "--limit", 2, "--guidance-sweep", "0,1", "--json")
    assert [r["guidance"] for r in out["runs"]] == [0.0, 1.0]
    assert out["runs"][0]["summary"] != out["runs"][1]["summary"]        # s changes the samples
    from difface_cli.main import cli

    table = CliRunner().invoke(cli, ["eval", "--model", str(models), "--data", str(root), "--split", "all",
                                     "--steps", "3", "--sampler", "ddim", "--regions", str(regions),
                                     "--limit", "1"])
    assert table.exit_code == 0 and "Lip-Sync" in table.output and "BA" in table.output


def test_eval_errors_exit_nonzero_naming_the_problem(trained, tmp_path):
    root, models, _ = trained
    proc = subprocess.run([sys.executable, "-m", "difface_cli.main", "eval", "--model", str(models),
                           "--data", str(tmp_path), "--json"], capture_output=True, text=True)
    assert proc.returncode == 2 and "unrecognised dataset layout" in proc.stderr and str(tmp_path) in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "difface_cli.main", "eval", "--model", str(models),
                           "--data", str(root), "--split", "all", "--steps", "2", "--json"],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "no lip regions for the 40-vertex topology" in proc.stderr
