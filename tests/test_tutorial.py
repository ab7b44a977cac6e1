"""docs/tutorial_edits.md, run as written: every ```sh block, in order, in an empty folder."""
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
from pxr import Sdf, Usd

TUTORIAL = Path(__file__).parents[1] / "docs" / "tutorial_edits.md"


def _commands() -> list[str]:
    blocks = re.findall(r"```sh\n(.*?)```", TUTORIAL.read_text(), flags=re.S)
    return [line for block in blocks for line in block.splitlines() if line.strip()]


def _points(stage_path: Path, frame: float) -> np.ndarray:
    stage = Usd.Stage.Open(str(stage_path))
    return np.asarray(stage.GetPrimAtPath("/Shot/Head/Face").GetAttribute("points").Get(frame))


def test_tutorial_commands_run_and_do_what_it_says(tmp_path):
    env = {**os.environ, "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}",
           "OMP_NUM_THREADS": "2"}
    commands = _commands()
    assert any(c.startswith("difface edit add") and "--key" in c for c in commands)
    states = {}
    for command in commands:
        run = subprocess.run(command, shell=True, cwd=tmp_path, env=env, capture_output=True, text=True)
        assert run.returncode == 0, f"{command}\n{run.stdout}\n{run.stderr}"
        if command.startswith("difface edit list"):
            states["list"] = run.stdout
        if command.startswith("difface preview"):
            states["key"] = _points(tmp_path / "sh010.usda", 60)
            states["pose85"] = _points(tmp_path / "sh010.usda", 85)
    assert "/Shot/Head/Face:open  applied" in states["list"] and "/Shot/Head/Face:breath  applied" in states["list"]
    np.testing.assert_array_equal(states["key"], states["pose85"])        # --key 60=85 met exactly
    assert (tmp_path / "preview" / "sh010.mp4").is_file()
    root = Sdf.Layer.FindOrOpen(str(tmp_path / "sh010.usda"))
    stack = list(root.subLayerPaths)
    # after `edit disable open` + process: breath re-applied on the first result, open's result gone
    assert "./sh010.difface.open.usdc" not in stack and stack[-1] == "./sh010.difface.usdc"
    assert stack.index("./sh010.edit.open.usda") < stack.index("./sh010.difface.usdc")
