"""Preview rendering speed: frames per second at 512x512 for the default head, per backend.

Each figure is render() on a talking default-head shot, counting what a frame costs end to end
inside the workers: reading the stage, drawing, writing the EXR (RGBA half, Z, N, ZIP) and the
JPEG proxy. Process start-up, the contact sheet and the movie are timed separately.

    .venv/bin/python benchmarks/bench_preview.py [--frames 96] [--resolution 512]
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=96)
    parser.add_argument("--resolution", type=int, default=512)
    parser.add_argument("--backends", default="vtk,raster")
    args = parser.parse_args()

    from hydra_preview import render
    from hydra_preview.sample_stage import build_sample_stage

    cores = len(os.sched_getaffinity(0))
    print(f"cores {cores}, load average {os.getloadavg()[0]:.2f} (the machine may be shared)")
    with tempfile.TemporaryDirectory(prefix="bench_preview_") as tmp:
        stage = Path(tmp) / "shot.usda"
        head = build_sample_stage(stage, n_frames=args.frames, fps=24.0)
        print(f"default head: {len(head.points)} points, {len(head.faces)} triangles, {args.frames} frames, "
              f"{args.resolution}x{args.resolution}")
        for backend in args.backends.split(","):
            for workers in sorted({1, cores}):
                out = Path(tmp) / f"{backend}_{workers}"
                start = time.perf_counter()
                report = render(stage, out, resolution=(args.resolution, args.resolution), backend=backend,
                                workers=workers, movie=True)
                total = time.perf_counter() - start
                print(f"{backend:6s} workers={workers}: {report.fps:6.1f} frames/s rendering + EXR + proxy "
                      f"({report.renderer}); whole call incl. start-up, contact sheet, movie: {total:5.2f} s")
        agreement(stage, args.resolution)


def agreement(stage: Path, size: int) -> None:
    """How closely the two backends agree on the most open-mouthed frame (same camera)."""
    import numpy as np

    from hydra_preview.raster import RasterRenderer
    from hydra_preview.scene import Shot, auto_camera
    from hydra_preview.vtk_backend import VtkRenderer, vtk_probe

    if vtk_probe() != "ok":
        print("backend agreement: VTK unavailable here")
        return
    shot = Shot(stage)
    frames = list(range(shot.frame_range()[0], shot.frame_range()[1] + 1))
    camera = auto_camera([shot], frames, 1.0)
    frame = frames[len(frames) // 4]
    meshes = shot.meshes(frame)
    a = RasterRenderer(size, size).render(meshes, camera)
    b = VtkRenderer(size, size).render(meshes, camera)
    both = a.coverage & b.coverage
    rgb = np.abs(a.rgba[..., :3] - b.rgba[..., :3])[both]
    dz = np.abs(a.depth[both] - b.depth[both])
    print(f"backend agreement at frame {frame}: coverage masks differ on {(a.coverage != b.coverage).mean():.4%} "
          f"of pixels; RGB mean abs diff {rgb.mean():.4f} (max {rgb.max():.4f}); "
          f"depth diff median {np.median(dz) * 1000:.5f} mm, > 1 mm on {(dz > 1e-3).mean():.4%} of pixels "
          f"(where a different surface wins at a silhouette); "
          f"normals mean dot {(a.normal[both] * b.normal[both]).sum(-1).mean():.5f}")


if __name__ == "__main__":
    main()
