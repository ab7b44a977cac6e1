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
        for backend in args.backends.split(","):
            breakdown(stage, backend, args.resolution, Path(tmp) / "breakdown")


def breakdown(stage: Path, backend: str, size: int, out: Path, frames: int = 24) -> None:
    """Mean milliseconds per step of one frame, in this process, over the first `frames` frames."""
    import numpy as np

    from hydra_preview.exr import frame_path, write_exr
    from hydra_preview.preview import _make_renderer, resolve_backend
    from hydra_preview.review import display_image, write_image
    from hydra_preview.scene import PreviewShot, auto_camera

    used, _ = resolve_backend(backend)
    if used != backend:
        return
    out.mkdir(exist_ok=True)
    shot = PreviewShot(stage)
    first = shot.frame_range()[0]
    camera = auto_camera([shot], list(range(first, first + frames)), 1.0)
    renderer = _make_renderer(backend, size, size)
    steps = {"read stage": [], "draw": [], "EXR write": [], "display + burn-in": [], "JPEG write": []}
    for frame in range(first, first + frames):
        t0 = time.perf_counter()
        meshes = shot.meshes(frame)
        t1 = time.perf_counter()
        image = renderer.render(meshes, camera)
        t2 = time.perf_counter()
        write_exr(frame_path(out, "b", frame, "exr"), image, {"frame": frame})
        t3 = time.perf_counter()
        pixels = display_image(image.rgba[..., :3], f"{frame:04d}")
        t4 = time.perf_counter()
        write_image(frame_path(out, "b", frame, "jpg"), pixels)
        t5 = time.perf_counter()
        for key, seconds in zip(steps, (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4)):
            steps[key].append(seconds * 1000)
    renderer.close()
    parts = ", ".join(f"{k} {np.mean(v[1:]):.1f}" for k, v in steps.items())   # frame 1 warms up
    print(f"{backend:6s} one process, ms per frame: {parts}; total {sum(np.mean(v[1:]) for v in steps.values()):.1f}")


def agreement(stage: Path, size: int) -> None:
    """How closely the two backends agree on the most open-mouthed frame (same camera)."""
    import numpy as np

    from hydra_preview.raster import RasterRenderer
    from hydra_preview.scene import PreviewShot, auto_camera
    from hydra_preview.vtk_backend import VtkRenderer, vtk_probe

    if vtk_probe() != "ok":
        print("backend agreement: VTK unavailable here")
        return
    shot = PreviewShot(stage)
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
