"""How faithful the ARKit weights are: re-posing the default head from the written weights against
the point cache of the same take, closures, and keyframes in weights.

    .venv/bin/python scripts/blendshape_fit.py --out /tmp/fit [--samples 3] [--sampler ddpm --steps 500]

Makes a shot of the bundled demo line on the rigged default head with ``difface:output = both``
(points and weights from one synthesis, in one result layer), then reads both back from the
composed stage: the points as written, the weights from the SkelAnimation, posed by UsdSkel's own
BlendShapeQuery. Lip figures use the head's ``lips`` region; closures use the demo line's phone
timings and the model card's rule (``difface_usd.metrics.bilabial_closure_rate``).
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

FACE = "/Shot/Head/Face"


def read_take(stage, take: int):
    from pxr import Usd, UsdGeom, UsdSkel, Vt

    from difface_usd.stage.export import select_take

    select_take(stage, stage.GetPrimAtPath("/Shot/Head"), take)
    mesh = stage.GetPrimAtPath(FACE)
    points_attr = UsdGeom.Mesh(mesh).GetPointsAttr()
    times = points_attr.GetTimeSamples()
    cache = np.stack([np.asarray(points_attr.Get(t)) for t in times])
    anim = UsdSkel.Animation(stage.GetPrimAtPath("/Shot/Head/DiffaceAnimation"))
    query = UsdSkel.BlendShapeQuery(UsdSkel.BindingAPI(mesh))
    rest = points_attr.Get(Usd.TimeCode.Default())
    posed = []
    for t in times:
        sub_w, sub_i, sub_p = query.ComputeSubShapeWeights(anim.GetBlendShapeWeightsAttr().Get(t))
        pts = Vt.Vec3fArray(rest)
        query.ComputeDeformedPoints(sub_w, sub_i, sub_p, query.ComputeBlendShapePointIndices(),
                                    query.ComputeSubShapePointOffsets(), pts)
        posed.append(np.asarray(pts))
    return np.array(times), cache, np.stack(posed)


def keyframe_errors(solver, head, cache) -> dict:
    """Weights of three kinds of keyframe pose, and how far re-posing them lands (lips, mm)."""
    from difface_usd.blendshapes import fit_error

    rng = np.random.default_rng(0)
    lips = head.regions["lips"]
    rig_pose = head.pose(rng.uniform(0, 1, (8, 52)).astype(np.float32) * (rng.uniform(size=(8, 52)) < 0.2))
    generated = cache[rng.choice(len(cache), 8, replace=False)]
    bump = np.exp(-np.sum((head.points - head.points[head.regions["lip_lower_mid"]].mean(0)) ** 2, 1) / 0.01 ** 2)
    sculpt = generated + (0.002 * bump)[None, :, None] * np.array([0, 0, 1.0])      # lower lip pushed 2 mm out
    out = {}
    for name, poses in (("rig pose", rig_pose), ("generated frame", generated), ("sculpt (+2 mm lower lip)", sculpt)):
        err = fit_error(solver, poses, solver.solve(poses), lips)
        out[name] = err.as_dict()
    return out


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", required=True)
    parser.add_argument("--samples", type=int, default=3)
    parser.add_argument("--sampler", default=None)
    parser.add_argument("--steps", type=int, default=None)
    args = parser.parse_args()

    from difface_usd.synth import synth_shot
    from difface_usd.assets import default_head
    from difface_usd.blendshapes import WeightSolver
    from difface_usd.metrics import MM, bilabial_closure_rate
    from difface_usd.stage.stage_io import open_stage

    out = Path(args.out).absolute()
    out.mkdir(parents=True, exist_ok=True)
    audio = ROOT / "difface_usd/data/demo/line.wav"
    phones = json.loads((ROOT / "difface_usd/data/demo/line.json").read_text())["phonemes"]
    summary = synth_shot(str(audio), str(out / "shot.usda"), force=True, output_mode="both", samples=args.samples,
                         sampler=args.sampler, steps=args.steps)
    print(f"shot {out / 'shot.usda'}: {summary.samples} take(s), output both, result {summary.output}")
    head = default_head()
    lips, up, lo = head.regions["lips"], head.regions["lip_upper_mid"], head.regions["lip_lower_mid"]
    stage = open_stage(out / "shot.usda")
    print("| take | lips mean mm | lips max mm | all-vertex mean mm | closure points | closure weights |")
    print("| --- | --- | --- | --- | --- | --- |")
    caches = []
    for take in range(summary.samples):
        times, cache, posed = read_take(stage, take)
        caches.append(cache)
        dist = np.linalg.norm(cache - posed, axis=-1) * MM
        tcps = stage.GetTimeCodesPerSecond()
        rate_points = bilabial_closure_rate(cache, up, lo, phones, tcps)
        rate_weights = bilabial_closure_rate(posed, up, lo, phones, tcps)
        print(f"| {take} | {dist[:, lips].mean():.4f} | {dist[:, lips].max():.3f} | {dist.mean():.4f} | "
              f"{rate_points:.1%} | {rate_weights:.1%} |")
    solver = WeightSolver(head.basis(), head.points)
    print("\nkeyframes in weights (lips, mm): the solve of each kind of keyframe pose")
    for name, err in keyframe_errors(solver, head, np.concatenate(caches)).items():
        print(f"  {name}: mean {err['meanMm']:.4f}, max {err['maxMm']:.3f}")


if __name__ == "__main__":
    main()
