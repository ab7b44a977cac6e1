"""Measure the seams of a keyframe edit: the face's frame-to-frame step at a range's edges against
the clip's own steps.

A shot of the bundled line is synthesized with the shipped models; `difface edit add` then keys
a jaw-open sculpt (the composed pose at the key frame plus ``--jaw`` x the default head's
``jawOpen`` target, written to a USD file) in the middle of a ``--width``-frame range, and the
shot is processed again. Printed (millimetres, the largest vertex displacement between
consecutive stage frames): the clip's median and 95th-percentile step before the edit, the
steps entering and leaving the range, the largest step inside it, and whether the key is met
exactly and the frames outside the range are bit-identical.

    .venv/bin/python scripts/edit_seams.py --out /tmp/seams [--steps 500 --sampler ddpm] [--json]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np


def steps_mm(points: np.ndarray) -> np.ndarray:
    """``[N-1]``: largest vertex displacement between consecutive frames, mm."""
    return np.linalg.norm(np.diff(points.astype(np.float64), axis=0), axis=-1).max(axis=-1) * 1000.0


def composed_points(shot: Path, prim: str) -> tuple[np.ndarray, np.ndarray]:
    from pxr import Usd

    stage = Usd.Stage.Open(str(shot))
    attr = stage.GetPrimAtPath(prim).GetAttribute("points")
    times = np.array(attr.GetTimeSamples())
    return times, np.stack([np.asarray(attr.Get(t), np.float32) for t in times])


def write_sculpt(path: Path, points: np.ndarray) -> None:
    from pxr import Usd, UsdGeom

    stage = Usd.Stage.CreateInMemory()
    UsdGeom.Mesh.Define(stage, "/Sculpt").GetPointsAttr().Set(points)
    stage.GetRootLayer().Export(str(path))


def measure(args) -> dict:
    from difface_usd.synth import synth_shot
    from difface_usd.assets import default_head
    from difface_usd.pipeline import process_stage
    from difface_usd.stage.edit_authoring import EditRequest, KeySource, add_edit

    out = Path(args.out).absolute()
    out.mkdir(parents=True, exist_ok=True)
    shot = out / "shot.usda"
    audio = args.audio or str(Path(__file__).parents[1] / "difface_usd/data/demo/line.wav")
    sampling = dict(steps=args.steps, sampler=args.sampler, seed=args.seed)
    synth_shot(audio, str(shot), force=True, **sampling)
    times, base = composed_points(shot, args.prim)
    start = float(times[0])
    key = start + (args.key if args.key is not None else len(times) // 2)
    first, last = key - args.width // 2, key + (args.width - 1) // 2
    k = int(key - start)
    sculpt = base[k] + np.float32(args.jaw) * default_head().blendshapes["jawOpen"]
    write_sculpt(out / "jaw_open.usda", sculpt)
    add_edit(shot, EditRequest(name="jaw", part="face", ranges=[(first, last)],
                               keys=[KeySource(key, file=str(out / "jaw_open.usda"))]))
    process_stage(shot, attach=True, **sampling)
    _, edited = composed_points(shot, args.prim)

    clip = steps_mm(base)
    after = steps_mm(edited)
    i, j = int(first - start), int(last - start)      # step i-1 enters the range, step j leaves it
    outside = (times < first) | (times > last)
    return {
        "shot": str(shot), "frames": len(times), "range": [first, last], "key": key, "jaw": args.jaw,
        "sampling": sampling,
        "clipMedianStepMm": round(float(np.median(clip)), 3), "clipP95StepMm": round(float(np.percentile(clip, 95)), 3),
        "entryStepMm": round(float(after[i - 1]), 3), "exitStepMm": round(float(after[j]), 3),
        "maxStepInsideMm": round(float(after[i:j].max()), 3),
        "keyOffsetMm": round(float(np.abs(sculpt - base[k]).max() * 1000), 3),
        "keyMetExactly": bool(np.array_equal(edited[k], sculpt)),
        "outsideBitIdentical": bool(np.array_equal(edited[outside], base[outside])),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, help="Folder for the shot and its layers.")
    parser.add_argument("--audio", help="Line to synthesize (default: the bundled demo line).")
    parser.add_argument("--prim", default="/Shot/Head/Face")
    parser.add_argument("--key", type=int, help="Key frame, as an offset from the shot's first frame (default: middle).")
    parser.add_argument("--width", type=int, default=16, help="Frames in the regenerated range.")
    parser.add_argument("--jaw", type=float, default=0.5, help="Weight of the jawOpen target added at the key.")
    parser.add_argument("--steps", type=int)
    parser.add_argument("--sampler", choices=["ddim", "ddpm"])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    figures = measure(args)
    if args.json:
        print(json.dumps(figures, indent=2))
    else:
        for name, value in figures.items():
            print(f"{name:>22}: {value}")
    return 0


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "2")
    sys.exit(main())
