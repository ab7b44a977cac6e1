"""Whisper window against speed: the shipped models with other audio windows, timed side by side.

    .venv/bin/python benchmarks/bench_windows.py [--windows 8,12,30] [--seconds 4] [--rounds 8]

For each window W a copy of the shipped checkpoints in a temporary folder, its JSON's audio
encoder set to W-second windows (face: every W - 2 s; head: the same, W s of speech each; the
shipped 8 s are that rule's W = 8, and 30 reproduces the 30 s windows shipped before 2026-12-20
but for the hops of lines past one window). Every round calls ``synthesize()`` once per window
(DDIM-50, s = 0.5, other speech each round, the feature cache cleared), in one process with the
models warm; the median s of compute per s of audio is printed. Lip-Sync of such copies:
``difface eval --model DIR`` (docs/farm.md). Nothing is asserted.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_e2e import speech  # noqa: E402


def window_copy(folder: Path, window: float) -> Path:
    """The shipped face and head checkpoints with ``window``-second Whisper windows."""
    from difface_usd.engine.api import DEFAULT_MODEL_DIR

    out = folder / f"w{window:g}"
    out.mkdir()
    for part in ("face", "head"):
        shutil.copy(DEFAULT_MODEL_DIR / f"{part}.safetensors", out / f"{part}.safetensors")
        config = json.loads((DEFAULT_MODEL_DIR / f"{part}.json").read_text())
        audio = {"window_s": window, "hop_s": window - 2.0}
        if part == "head":
            audio["speech_s"] = window
        config["audio_encoder"]["config"] = audio
        (out / f"{part}.json").write_text(json.dumps(config))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--windows", default="8,12,30")
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--rounds", type=int, default=8)
    args = ap.parse_args()
    import torch

    from difface_usd.engine.api import load_models, synthesize
    from difface_usd.engine.audio import clear_memory_cache

    windows = [float(w) for w in args.windows.split(",")]
    with tempfile.TemporaryDirectory() as tmp:
        models = {w: load_models(window_copy(Path(tmp), w)) for w in windows}
        for m in models.values():
            synthesize(speech(1.0), model=m, steps=2)                      # warm
        times: dict[float, list[float]] = {w: [] for w in windows}
        for rnd in range(args.rounds):
            for w, m in models.items():
                audio = speech(args.seconds, offset=rnd)
                clear_memory_cache()
                t0 = time.perf_counter()
                synthesize(audio, model=m, sampler="ddim", steps=50, guidance=0.5, seed=rnd)
                times[w].append((time.perf_counter() - t0) / args.seconds)
    print(f"{args.seconds:g} s line, DDIM-50, s = 0.5, {torch.get_num_threads()} threads, median of {args.rounds} "
          f"interleaved rounds, load average {os.getloadavg()[0]:.1f} at end (s compute per s audio):")
    for w in windows:
        print(f"  {w:>4g} s window: {statistics.median(times[w]):.4f}  (fastest {min(times[w]):.4f})")


if __name__ == "__main__":
    main()
