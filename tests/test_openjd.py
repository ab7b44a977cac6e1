"""`difface farm openjd`: a valid OpenJD template whose tasks process shots, run with `openjd run`."""
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from helpers_usd import tiny_shot

openjd_model = pytest.importorskip("openjd.model")


def _difface(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "difface_cli.main", *map(str, args)], capture_output=True,
                          text=True, cwd=cwd)


@pytest.mark.parametrize("chunk", [None, 2])
def test_template_validates_and_carries_difface_env(tmp_path, chunk):
    shots = [tmp_path / f"sh{i}" / "shot.usda" for i in range(3)]
    args = ["farm", "openjd", *shots, "-o", tmp_path / "job.yaml", "--steps", "3"]
    run = _difface(*args, *(["--chunk-size", chunk] if chunk else []))
    assert run.returncode == 0, run.stderr
    template = yaml.safe_load((tmp_path / "job.yaml").read_text())
    openjd_model.decode_job_template(template=template)           # raises when invalid
    env = json.loads(_difface("env", "--json").stdout)
    assert template["jobEnvironments"][0]["variables"] == env
    (param,) = template["steps"][0]["parameterSpace"]["taskParameterDefinitions"]
    if chunk:
        chunks = [Path(p).read_text().split() for p in param["range"]]
        assert chunks == [[str(shots[0]), str(shots[1])], [str(shots[2])]]
    else:
        assert param["range"] == [str(s) for s in shots]
    assert template["steps"][0]["script"]["actions"]["onRun"]["args"][-2:] == ["--steps", "3"]


@pytest.mark.skipif(shutil.which("openjd", path=os.path.dirname(sys.executable)) is None, reason="openjd-cli")
def test_openjd_run_processes_a_shot_end_to_end(tmp_path, tiny_model):
    shot = tiny_shot(tmp_path / "sh010", seconds=1.0)
    job = tmp_path / "job.yaml"
    run = _difface("farm", "openjd", shot, "-o", job, "--model", tiny_model, "--steps", "3")
    assert run.returncode == 0, run.stderr
    openjd = os.path.join(os.path.dirname(sys.executable), "openjd")
    out = subprocess.run([openjd, "run", str(job), "--step", "Process"], capture_output=True, text=True,
                         cwd=tmp_path)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-2000:]
    result = tmp_path / "sh010" / "shot.difface.usdc"
    assert result.is_file()
    assert '"written": true' in out.stdout
    from pxr import Sdf

    assert Sdf.Layer.FindOrOpen(str(result)).customLayerData["difface"]["steps"] == 3
