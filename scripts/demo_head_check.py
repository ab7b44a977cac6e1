"""Where the demo's takes look: per-take mean head rotation of a shot written by ``difface demo``.

    .venv/bin/difface demo --out /tmp/demo --no-render
    .venv/bin/python scripts/demo_head_check.py /tmp/demo/shot.usda

Reads the composed stage: for each take of the ``diffaceSample`` variant set, the time samples of
``xformOp:orient:difface`` as axis-angle degrees (x nod, y turn, z tilt) and prints, per take, the
mean per axis (issue 13: a take looks at the camera on average when the magnitude of its mean turn
is under 2 degrees) and the mean absolute turn (which also counts the motion around that mean). ``--json`` prints the figures as JSON.
"""
from __future__ import annotations

import argparse
import json
import sys

import numpy as np
from pxr import Usd
from scipy.spatial.transform import Rotation

from difface_usd.stage import names


def head_prims(stage: Usd.Stage):
    return [p for p in stage.Traverse() if p.GetAttribute(names.ORIENT_OP)]


def take_rotations(stage: Usd.Stage) -> dict[str, np.ndarray]:
    """Variant name -> ``[N, 3]`` axis-angle degrees of the first animated head, each take selected in turn."""
    out = {}
    for prim in head_prims(stage):
        host = next((p for p in [prim, *prim.GetAllChildren(), *_ancestors(prim)]
                     if p.GetVariantSets().HasVariantSet(names.VARIANT_SET)), None)
        variants = host.GetVariantSets().GetVariantSet(names.VARIANT_SET) if host else None
        for name in (variants.GetVariantNames() if variants else [""]):
            if variants:
                variants.SetVariantSelection(name)
            attr = prim.GetAttribute(names.ORIENT_OP)
            quats = [attr.Get(t) for t in attr.GetTimeSamples()]
            xyzw = np.array([[*q.GetImaginary(), q.GetReal()] for q in quats], dtype=np.float64)
            out[name or "take"] = np.degrees(Rotation.from_quat(xyzw).as_rotvec())
        return out
    raise SystemExit("no animated head (xformOp:orient:difface) on the stage")


def _ancestors(prim: Usd.Prim):
    while prim.GetParent():
        prim = prim.GetParent()
        yield prim


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("shot")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    stage = Usd.Stage.Open(args.shot)
    session = stage.GetSessionLayer()
    with Usd.EditContext(stage, session):   # variant selections go to the session layer: nothing is written
        figures = {name: {"mean_deg": [round(float(v), 2) for v in rot.mean(0)],
                          "mean_abs_turn_deg": round(float(np.abs(rot[:, 1]).mean()), 2)}
                   for name, rot in take_rotations(stage).items()}
    if args.json:
        print(json.dumps(figures, indent=2))
    else:
        for name, fig in figures.items():
            print(f"{name}: mean (nod, turn, tilt) {fig['mean_deg']} deg, mean |turn| {fig['mean_abs_turn_deg']} deg")
    return 0


if __name__ == "__main__":
    sys.exit(main())
