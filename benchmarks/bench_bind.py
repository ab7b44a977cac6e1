"""How long `difface bind` takes on 10k- and 100k-vertex characters (the remeshed default head at
two resolutions), plus the per-frame cost of the transfer and of the fold guard on a real take (the
bundled demo line at DDIM-10: a moving face, since the transfer skips what rests).

    .venv/bin/python benchmarks/bench_bind.py [--sizes 10k,100k] [--process]

``--process`` also runs `difface process` on the demo line for each size (DDPM-500, 30 tcps),
``--repeat`` times (3), and prints the medians of its time, of how much of it the transfer and
the fold guard took (``transferSeconds``, ``foldGuardSeconds``: every call inside a run, timed;
``restSeconds``: the rest, the time issue 9 measures against) and of their share of the rest
(``transferShare``; ``transferAndGuardShare`` with the guard), and what the fold guard did.
``blinkRepairCheck``: what the blink repair leaves breaking on its own check poses
(``characters.blinks.repair_check``).
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

# remeshed(reduction, subdivide) giving about this many vertices
SIZES = {"10k": (0.4, 1), "100k": (0.6, 3)}


class _Timed:
    """Sums the time spent in a method while active (the process run's transfer and guard calls)."""

    def __init__(self, owner, name: str):
        self.owner, self.name, self.seconds = owner, name, 0.0
        self.original = getattr(owner, name)

    def __enter__(self):
        def timed(*args, **kwargs):
            started = time.perf_counter()
            try:
                return self.original(*args, **kwargs)
            finally:
                self.seconds += time.perf_counter() - started
        setattr(self.owner, self.name, timed)
        return self

    def __exit__(self, *exc):
        setattr(self.owner, self.name, self.original)


def process_demo(character, folder: Path, repeat: int = 1) -> dict:
    """``difface process`` of the demo line (model defaults, 30 tcps, 6 s) on ``character``, bound
    through USD as `difface bind` does, ``repeat`` times: the median of its time, of the transfer's
    and fold guard's part of it and of their share of the rest, and what the fold guard did (the
    result's provenance)."""
    import difface_usd
    from pxr import Sdf

    from difface_usd.characters.binding import Binding
    from difface_usd.characters.folds import FoldGuard

    from difface_usd.pipeline import process_stage
    from difface_usd.stage.binding import bind_prim
    from difface_usd.stage.character_asset import MESH, write_character_asset
    from difface_usd.stage.shot import write_shot

    audio = Path(difface_usd.__file__).resolve().parent / "data" / "demo" / "line.wav"
    _, layer = bind_prim(write_character_asset(folder / "asset.usda", character), MESH)
    shot = write_shot(folder / "shot.usda", layer, audio=str(audio), tcps=30.0, duration=6.0)
    runs = []
    for _ in range(repeat):
        with _Timed(Binding, "transfer") as transfer, _Timed(FoldGuard, "apply") as guarding:
            started = time.perf_counter()
            summary = process_stage(shot, attach=True, force=True, seed=0)
            seconds = time.perf_counter() - started
        rest = seconds - transfer.seconds - guarding.seconds
        runs.append({"processSeconds": seconds, "transferSeconds": transfer.seconds,
                     "foldGuardSeconds": guarding.seconds, "restSeconds": rest,
                     "transferShare": transfer.seconds / rest,
                     "transferAndGuardShare": (transfer.seconds + guarding.seconds) / rest})
    record = Sdf.Layer.FindOrOpen(summary.output).customLayerData["difface"]["targets"]
    guard = dict(next(iter(record.values()))["binding"]["foldGuard"])
    out = {key: round(float(np.median([run[key] for run in runs])), 3) for key in runs[0]}
    return {**out, "runs": repeat, "guardedFrames": len(guard["frames"]), "unresolvedFrames": len(guard["unresolved"]),
            "maxGuardChange": round(float(guard["maxChange"]), 5)}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--sizes", default="10k,100k")
    parser.add_argument("--process", action="store_true",
                        help="also `difface process` the demo line on each (binds once more, through USD)")
    parser.add_argument("--repeat", type=int, default=3, help="--process: runs of `difface process`, medians printed")
    args = parser.parse_args()
    from difface_usd.characters import CharacterMesh, bind, make
    from difface_usd.characters.blinks import repair_check
    from difface_usd.characters.folds import FoldGuard
    from difface_usd.engine.api import synthesize
    from difface_usd.shipped import DATA_DIR

    frames = synthesize(str(DATA_DIR / "demo" / "line.wav"), sampler="ddim", steps=10).face[0]
    report = {}
    for size in args.sizes.split(","):
        reduction, subdivide = SIZES[size]
        character = make.remeshed(reduction=reduction, subdivide=subdivide)
        mesh = CharacterMesh.from_polygons(character.name, character.points, np.full(len(character.faces), 3),
                                           character.faces.ravel())
        started = time.perf_counter()
        binding = bind(mesh)
        seconds = time.perf_counter() - started
        binding.transfer(frames[:1])
        started = time.perf_counter()
        carried = binding.transfer(frames)
        middle = time.perf_counter()
        FoldGuard.for_binding(binding, mesh.triangles).apply(carried)
        ms = 1000 / len(frames)
        report[size] = {"vertices": mesh.n_vertices, "triangles": len(mesh.triangles),
                        "bindSeconds": round(seconds, 2),
                        "transferMsPerFrame": round((middle - started) * ms, 2),
                        "foldGuardMsPerFrame": round((time.perf_counter() - middle) * ms, 2),
                        "faceMedianMm": binding.residuals_mm["faceMedian"],
                        "blinkRepairCheck": repair_check(binding, mesh.triangles)}
        if args.process:
            with tempfile.TemporaryDirectory() as tmp:
                report[size].update(process_demo(character, Path(tmp), repeat=args.repeat))
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
