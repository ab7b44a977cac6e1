"""Denoising-loop time at each sampling thread count (``$DIFFACE_SAMPLING_THREADS``), per part.

    .venv/bin/python benchmarks/bench_threads.py [--lengths 2,60] [--counts 1,2] [--steps 500] [--rounds 3]

``synthesize()`` with warm shipped models, DDPM at s = 0.5, speech input; the clip's audio is
encoded before the clock starts (cached), so the figures are the face and the head loops alone.
Medians over interleaved rounds; nothing is asserted. Backs the default of engine/threads.py.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_e2e import speech  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--lengths", default="2,60")
    ap.add_argument("--counts", default="1,2")
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    import torch

    from difface_usd.engine.api import load_models, synthesize
    from difface_usd.engine.threads import ENV

    counts = [int(c) for c in args.counts.split(",")]
    torch.set_num_threads(max(counts))
    models = load_models()
    times: dict[tuple, list[float]] = {}
    for sec in (float(x) for x in args.lengths.split(",")):
        audio = speech(sec)
        synthesize(audio, model=models, steps=1)                        # encodes (and caches) the clip
        for _ in range(args.rounds):
            for count in counts:
                os.environ[ENV] = str(count)
                for part in ("face", "head"):
                    t0 = time.perf_counter()
                    synthesize(audio, model=models, sampler="ddpm", steps=args.steps, guidance=0.5, parts=(part,))
                    times.setdefault((sec, count, part), []).append(time.perf_counter() - t0)
    print(f"face / head loops, DDPM-{args.steps}, s = 0.5, median of {args.rounds} rounds, seconds "
          f"(load average {os.getloadavg()[0]:.2f} at end):")
    print(f"{'audio':>7} {'threads':>8} {'face':>8} {'head':>8} {'both':>8}")
    for (sec, count, part) in times:
        if part == "face":
            f, h = (statistics.median(times[(sec, count, p)]) for p in ("face", "head"))
            print(f"{sec:>6g}s {count:>8d} {f:>8.3f} {h:>8.3f} {f + h:>8.3f}")


if __name__ == "__main__":
    main()
