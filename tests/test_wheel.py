"""A regular install works: build the wheel, install it into a fresh venv outside the checkout and
run `difface env` and `difface synth` there.

To stay cheap the fresh venv borrows the third-party packages of the running one through a
``.pth`` line (a plain path line: the editable install's own ``.pth`` hooks there are not run),
while the wheel itself installs with ``--no-deps``. Every difface module must then come from the
fresh venv, never from the checkout.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OURS = ("difface_usd", "difface_cli", "difface_usd_schemas", "hydra_preview")


def _sources(dest: Path) -> Path:
    """The tracked files of the checkout (a build writes build/ and *.egg-info beside them)."""
    listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"], cwd=ROOT, capture_output=True, check=False)
    files = [f for f in listed.stdout.decode().split("\0") if f] if listed.returncode == 0 else []
    if not files:
        pytest.skip("not a git checkout: cannot tell the project's files from build products")
    for name in files:
        if (ROOT / name).is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, dest / name)
    return dest


def _run(args, **kwargs):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PXR_PLUGINPATH_NAME")}
    done = subprocess.run([str(a) for a in args], capture_output=True, text=True, env=env, **kwargs)
    assert done.returncode == 0, done.stdout + done.stderr
    return done.stdout


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    work = tmp_path_factory.mktemp("wheel")
    src = _sources(work / "src")
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", work / "dist", src],
         cwd=work)
    wheel = next((work / "dist").glob("difface_usd-*.whl"))
    venv = work / "venv"
    _run([sys.executable, "-m", "venv", "--without-pip", venv], cwd=work)
    python = venv / "bin" / "python"
    _run([sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "--no-index", "-q", wheel],
         cwd=work)
    site = Path(_run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], cwd=work).strip())
    (site / "borrowed_dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    return wheel, venv, site


def test_wheel_holds_every_package_and_the_data(installed):
    wheel, _, _ = installed
    names = set(zipfile.ZipFile(wheel).namelist())
    for package in ("difface_usd/engine/models", "difface_usd/engine/audio", "difface_usd/stage",
                    "difface_usd/assets", "difface_usd/corpus", "difface_usd/datasets", "difface_cli/commands",
                    "hydra_preview"):
        assert f"{package}/__init__.py" in names, package
    for data in ("difface_usd/data/models/face.safetensors", "difface_usd/data/models/head.json",
                 "difface_usd/data/default_head.npz", "difface_usd/data/demo/line.wav",
                 "difface_usd_schemas/plugInfo.json", "difface_usd_schemas/generatedSchema.usda"):
        assert data in names, data
    # every module of the source tree is in the wheel
    for folder, installed_as in (("difface_usd", "difface_usd"), ("cli", "difface_cli"), ("hydra_preview", "hydra_preview")):
        for module in (ROOT / folder).rglob("*.py"):
            assert f"{installed_as}/{module.relative_to(ROOT / folder).as_posix()}" in names, module


def test_installed_difface_runs_env_and_synth_outside_the_checkout(installed, tmp_path):
    _, venv, site = installed
    python, difface = venv / "bin" / "python", venv / "bin" / "difface"
    where = json.loads(_run([python, "-c", "import json, importlib; print(json.dumps({m: importlib.import_module(m)"
                                           ".__file__ for m in %r}))" % (OURS + ("difface_usd.engine.api",
                                                                                 "difface_cli.commands.synth"),)],
                            cwd=tmp_path))
    for module, path in where.items():
        assert Path(path).is_relative_to(site), (module, path)

    env = json.loads(_run([difface, "env", "--json"], cwd=tmp_path))
    assert Path(env["PXR_PLUGINPATH_NAME"]).is_relative_to(site)

    line = site / "difface_usd" / "data" / "demo" / "line.wav"
    summary = json.loads(_run([difface, "synth", line, "-o", tmp_path / "shot.usda", "--sampler", "ddim",
                               "--steps", "2", "--json"], cwd=tmp_path))
    assert summary["written"] and Path(summary["output"]).is_file()
    assert summary["output"] == str(tmp_path / "shot.difface.usdc")
