"""Blendshape output cost for a long line: solve time per frame (and as % of synthesis), layer sizes.

    .venv/bin/python benchmarks/bench_blendshapes.py [--seconds 60] [--tcps 24] [--sampler ddpm --steps 500]

The line is the bundled demo clip repeated to ``--seconds``. Synthesis is the public
``difface_usd.synthesize`` with the shipped models (default: their own sampler and steps). The
weights are solved on the default head's 52 ARKit targets; both result layers (points, and
blendShapes weights) are written by the product's own writer for the same take, on stage frames.
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def long_line(seconds: float) -> tuple[np.ndarray, int]:
    from difface_usd.audio_io import load_audio

    clip, rate = load_audio(Path(__file__).resolve().parents[1] / "difface_usd/data/demo/line.wav")
    reps = int(np.ceil(seconds * rate / len(clip)))
    return np.tile(clip, reps)[: int(seconds * rate)], rate


def layer_sizes(points, weights, head, tcps: float, folder: Path) -> tuple[int, int]:
    import difface_usd.stage  # noqa: F401  (schemas first)
    from pxr import Gf, Vt
    from difface_usd.assets import ARKIT_NAMES
    from difface_usd.stage.skel_writer import SkelResult
    from difface_usd.stage.timing import ShotTiming
    from difface_usd.stage.writer import TargetResult, write_result_layer

    shot = ShotTiming(1.0, len(points), tcps)
    as_points = TargetResult(shot, face_path="/Shot/Head/Face", points=points[None])
    skel = SkelResult(mesh="/Shot/Head/Face", skeleton="/Shot/Head/DiffaceSkel",
                      animation="/Shot/Head/Face/DiffaceAnimation", shape_names=ARKIT_NAMES,
                      joints=Vt.TokenArray(["root"]), translations=Vt.Vec3fArray([Gf.Vec3f(0)]),
                      rotations=Vt.QuatfArray([Gf.Quatf(1)]), scales=Vt.Vec3hArray([Gf.Vec3h(1)]),
                      weights=weights[None], bind=True)
    as_weights = TargetResult(shot, face_path="/Shot/Head/Face", skel=skel)
    sizes = []
    for name, result in (("points.usdc", as_points), ("weights.usdc", as_weights)):
        write_result_layer(folder / name, [result], tcps, {"toolVersion": "bench"})
        sizes.append((folder / name).stat().st_size)
    return sizes[0], sizes[1]


def timed(step) -> tuple[float, float]:
    """Median (wall, CPU) seconds of three runs of ``step()``."""
    runs = []
    for _ in range(3):
        clock, cpu = time.perf_counter(), time.process_time()
        step()
        runs.append((time.perf_counter() - clock, time.process_time() - cpu))
    return float(np.median([r[0] for r in runs])), float(np.median([r[1] for r in runs]))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seconds", type=float, default=60.0)
    parser.add_argument("--tcps", type=float, default=24.0)
    parser.add_argument("--sampler", default=None)
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()

    import torch

    torch.set_num_threads(args.threads)
    import difface_usd
    from difface_usd.assets import default_head
    from difface_usd.blendshapes import WeightSolver, fit_error
    from difface_usd.stage.constraints import face_on_stage
    from difface_usd.stage.timing import ShotTiming

    print(f"cores {len(os.sched_getaffinity(0))}, threads {args.threads}, load average {os.getloadavg()[0]:.2f} "
          "(the machine may be shared)")
    audio = long_line(args.seconds)
    clock, cpu = time.perf_counter(), time.process_time()
    out = difface_usd.synthesize(audio, sampler=args.sampler, steps=args.steps)
    synth_s, synth_cpu = time.perf_counter() - clock, time.process_time() - cpu
    parts = out.provenance["parts"]["face"]
    print(f"synthesize {args.seconds:g} s line ({out.face.shape[1]} model frames, {parts['sampler']}-{parts['steps']}): "
          f"{synth_s:.2f} s wall, {synth_cpu:.2f} s CPU")

    head = default_head()
    clock = time.perf_counter()
    solver = WeightSolver(head.basis(), head.points)
    setup_s = time.perf_counter() - clock
    stage_points = face_on_stage(out.face, out.fps, ShotTiming(1.0, int(round(args.seconds * args.tcps)), args.tcps))[0]
    n = len(stage_points)
    print(f"solver setup (52x52 normal matrix over {len(solver.region)} vertices): {setup_s * 1000:.1f} ms")
    # what the pipeline does per take: solve, then the fit it records in the provenance
    weights = solver.solve(stage_points)
    timings = {"solve": timed(lambda: solver.solve(stage_points)),
               "fit": timed(lambda: fit_error(solver, stage_points, weights, solver.region))}
    for label, (wall, cpu) in timings.items():
        print(f"{label} {n} stage frames (median of 3): {wall:.3f} s wall = {wall / n * 1000:.3f} ms/frame, "
              f"{cpu:.3f} s CPU = {cpu / n * 1000:.3f} ms/frame")
    total_wall, total_cpu = (sum(t[i] for t in timings.values()) for i in (0, 1))
    fit = fit_error(solver, stage_points, weights, solver.region)
    print(f"fit: {fit.mean_mm:.4f} mm mean, {fit.max_mm:.3f} mm max over the face")
    print(f"share of synthesis (setup + solve + fit): {(setup_s + total_wall) / synth_s * 100:.2f} % of wall time, "
          f"{total_cpu / synth_cpu * 100:.2f} % of CPU time")
    with tempfile.TemporaryDirectory(prefix="bench_bs_") as tmp:
        points_bytes, weights_bytes = layer_sizes(stage_points, weights, head, args.tcps, Path(tmp))
    print(f"result layer at {args.tcps:g} tcps: points {points_bytes / 2**20:.2f} MiB, weights "
          f"{weights_bytes / 2**10:.1f} KiB: {points_bytes / weights_bytes:.0f}x smaller")


if __name__ == "__main__":
    main()
