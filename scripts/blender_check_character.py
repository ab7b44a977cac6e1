"""Does Blender (PyPI ``bpy``, no difface plugin) see a bound character animated?

Run it with a Python that has ``bpy`` (4.5), not the project venv:

    .venv/bin/python scripts/blender_character_shot.py OUT      # makes OUT/shot.usda, OUT/expected.npz
    /path/to/bpy-python scripts/blender_check_character.py OUT/shot.usda OUT/expected.npz

``EXPECTED.npz`` holds ``prim`` (the mesh path), ``frames`` and ``points`` [F, V, 3] as usd-core
composes them (``scripts/blender_check_character.py`` itself never imports pxr). Prints one JSON line and
exits 1 when Blender's evaluated vertices differ from usd-core's by more than 1e-5 units.
"""
from __future__ import annotations

import json
import sys

import numpy as np


def main(shot: str, expected: str) -> int:
    import bpy

    want = np.load(expected)
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.usd_import(filepath=shot)
    name = str(want["prim"]).rsplit("/", 1)[-1]
    obj = next(o for o in bpy.context.scene.objects if o.type == "MESH" and o.name.startswith(name))
    worst, counts = 0.0, set()
    for frame, points in zip(want["frames"], want["points"]):
        bpy.context.scene.frame_set(int(frame))
        mesh = obj.evaluated_get(bpy.context.evaluated_depsgraph_get()).to_mesh()
        got = np.array([v.co[:] for v in mesh.vertices])
        counts.add(len(got))
        worst = max(worst, float(np.abs(got - points).max()) if got.shape == points.shape else float("inf"))
    moved = float(np.abs(want["points"][-1] - want["points"][0]).max())
    report = {"object": obj.name, "modifiers": [m.type for m in obj.modifiers], "vertices": sorted(counts),
              "frames": [int(f) for f in want["frames"]], "maxDifference": worst, "motionBetweenFrames": moved}
    print(json.dumps(report))
    return 0 if worst < 1e-5 and moved > 0 else 1


if __name__ == "__main__":
    sys.exit(main(*sys.argv[1:3]))
