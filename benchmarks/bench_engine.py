"""Engine speed and memory: seconds of compute per second of audio, peak RSS, FLOPs per step.

    .venv/bin/python benchmarks/bench_engine.py [--seconds 10] [--threads 2] [--vertices N] [--quick]

Models have the default architecture at the default head's vertex count (untrained weights with
a non-zero decoder: speed does not depend on what the weights learned). Every figure is measured
here, on this machine, when the script runs; nothing is asserted.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")   # as difface_usd.engine does; before torch loads

import numpy as np  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from difface_usd.engine.diffusion import NoiseSchedule, make_scheduler  # noqa: E402
from difface_usd.engine.models import FaceDenoiser, HeadDenoiser  # noqa: E402
from difface_usd.engine.sampling import Clip, SamplingPlan, sample  # noqa: E402

FPS = 30.0
FEATURE_DIM = 384   # whisper-tiny.en


def default_vertices() -> int:
    try:
        from difface_usd.assets import default_head

        return int(default_head().points.shape[0])
    except Exception:   # asset missing in this build: the size the design calls for
        return 4500


def build(vertices: int):
    torch.manual_seed(0)
    face, head = FaceDenoiser(vertices, FEATURE_DIM), HeadDenoiser(FEATURE_DIM)
    for m in (face, head):
        torch.nn.init.normal_(m.decoder.weight, std=0.01)
        m.eval()
    return face, head


def run_part(model, frames: int, sampler: str, steps: int, guidance: float, seed: int = 0,
             space: str = "auto") -> float:
    """Seconds to sample one clip of ``frames`` (condition prepared outside the timed region)."""
    feats = torch.randn(1, frames, FEATURE_DIM, generator=torch.Generator().manual_seed(seed))
    with torch.inference_mode():
        cond = model.condition(feats, frames)
    plan = SamplingPlan(make_scheduler(sampler, NoiseSchedule(500)), steps=steps, guidance=guidance,
                        space=space, bounds=wide_bounds(model))
    t0 = time.perf_counter()
    sample(model, Clip(cond, torch.Generator().manual_seed(seed)), plan)
    return time.perf_counter() - t0


def wide_bounds(model) -> dict:
    """A training-data box like the shipped checkpoints carry (never reached here): the clamp's
    cost is part of every figure."""
    d, c = model.decoder.out_features, model.encoder.out_features
    box = {"bounds.x0_low": torch.full((d,), -1e6), "bounds.x0_high": torch.full((d,), 1e6)}
    if model.linear_input:
        box.update({"bounds.u0_low": torch.full((c,), -1e6), "bounds.u0_high": torch.full((c,), 1e6)})
    return box


def audio_encoding(seconds: float) -> str:
    try:
        from difface_usd.engine.audio import get_encoder

        enc = get_encoder("whisper-tiny.en")
        sr = 16000
        t = np.arange(int(seconds * sr)) / sr
        wav = (0.3 * np.sin(2 * np.pi * 180 * t) * (0.5 + 0.5 * np.sin(2 * np.pi * 4 * t))).astype(np.float32)
        enc.encode(wav[:sr], sr, 30)   # load weights outside the timed region
        t0 = time.perf_counter()
        enc.encode(wav, sr, int(round(seconds * FPS)))
        return f"{(time.perf_counter() - t0) / seconds:.4f}"
    except Exception as exc:   # weights not installed: say so instead of inventing a figure
        return f"n/a ({type(exc).__name__}: {exc})"[:80]


def count_flops(model, frames: int, guidance: float) -> tuple[float, float]:
    """``(per step, once per clip)`` FLOPs (2 x multiply-adds) of sampling, from the layer shapes.

    Module hooks count the network; a 2-step run minus a 1-step run isolates one non-final step.
    The encoder-space sampler's two ``C x C`` products per frame (x0 mix and noise factor) are
    added by hand.
    """
    total = [0.0]

    def hook(mod, inp, out):
        if isinstance(mod, torch.nn.Linear):
            total[0] += 2.0 * inp[0].numel() / inp[0].shape[-1] * mod.in_features * mod.out_features
        elif isinstance(mod, (torch.nn.Conv1d, torch.nn.ConvTranspose1d)):
            k = mod.kernel_size[0]
            t_out = out.shape[-1] if isinstance(mod, torch.nn.Conv1d) else inp[0].shape[-1]
            total[0] += 2.0 * out.shape[0] * t_out * mod.in_channels * mod.out_channels * k

    handles = [m.register_forward_hook(hook) for m in model.modules()
               if isinstance(m, (torch.nn.Linear, torch.nn.Conv1d, torch.nn.ConvTranspose1d))]
    try:
        run_part(model, frames, "ddim", 1, guidance)
        once = total[0]
        total[0] = 0.0
        run_part(model, frames, "ddim", 2, guidance)
        per_step = total[0] - once
    finally:
        for h in handles:
            h.remove()
    if model.linear_input:
        c = model.encoder.out_features
        per_step += 2 * 2.0 * frames * c * c
    return per_step, once


def matmul_rate(vertices: int, dtype=torch.float32) -> float:
    """GFLOP/s of the FC layers' own shape: [1024, V*3] @ [V*3, 64]."""
    a = torch.randn(1024, vertices * 3).to(dtype)
    b = torch.randn(vertices * 3, 64).to(dtype)
    for _ in range(3):
        a @ b
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < 1.0:
        a @ b
        n += 1
    return 2.0 * 1024 * vertices * 3 * 64 * n / (time.perf_counter() - t0) / 1e9


def save_pair(face, head, folder: Path) -> None:
    """Checkpoints for the benchmark models, so the memory runs go through ``synthesize``."""
    from difface_usd.engine.audio import get_encoder
    from difface_usd.engine.checkpoints import save_model

    encoder = get_encoder("whisper-tiny.en")
    common = {"fps": FPS, "styles": [], "diffusion": {"n_steps": 500},
              "audio_encoder": {"name": encoder.name, "config": encoder.config()}}
    template = torch.zeros(face.n_vertices, 3)
    save_model(folder / "face", face, {**common, "part": "face", "normalisation": {"scale": 0.001},
                                       "defaults": {"sampler": "ddpm", "steps": 500, "guidance": 0.5}},
               {"template": template})
    save_model(folder / "head", head, {**common, "part": "head", "normalisation": {"mean": [0.0] * 3, "std": [0.1] * 3},
                                       "defaults": {"sampler": "ddpm", "steps": 500, "guidance": 1.0}})


def peak_rss_child(seconds: float, vertices: int, threads: int) -> None:
    """Child process: ``synthesize`` a clip of ``seconds`` (Whisper encoding, face and head; two
    DDPM steps, since memory does not grow with the step count) and print its peak RSS."""
    import tempfile

    from difface_usd.engine.api import synthesize

    torch.set_num_threads(threads)
    sr = 16000
    t = np.arange(int(seconds * sr)) / sr
    wav = (0.3 * np.sin(2 * np.pi * 180 * t) * (0.5 + 0.5 * np.sin(2 * np.pi * 4 * t))).astype(np.float32)
    with tempfile.TemporaryDirectory() as folder:
        save_pair(*build(vertices), Path(folder))
        t0 = time.perf_counter()
        out = synthesize((wav, sr), model=folder, steps=2)
        elapsed = time.perf_counter() - t0
    print(json.dumps({"peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024),
                      "frames": int(out.face.shape[1]), "seconds_2_steps": round(elapsed, 1)}))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="clip length for the speed figures")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--vertices", type=int, default=None)
    ap.add_argument("--quick", action="store_true", help="skip the 600 s memory run")
    ap.add_argument("--child-rss", type=float, help=argparse.SUPPRESS)
    args = ap.parse_args()
    vertices = args.vertices or default_vertices()
    if args.child_rss:
        peak_rss_child(args.child_rss, vertices, args.threads)
        return
    torch.set_num_threads(args.threads)
    sec, frames = args.seconds, int(round(args.seconds * FPS))
    face, head = build(vertices)
    rows = [("audio encoding (whisper-tiny.en)", audio_encoding(sec))]
    t_face = run_part(face, frames, "ddpm", 500, 0.5)
    t_head = run_part(head, frames, "ddpm", 500, 1.0)
    rows += [("face ddpm 500 steps, guidance 0.5", f"{t_face / sec:.4f}"),
             ("head ddpm 500 steps", f"{t_head / sec:.4f}"),
             ("face + head ddpm 500", f"{(t_face + t_head) / sec:.4f}")]
    for steps in (25, 50):
        t = run_part(face, frames, "ddim", steps, 0.5) + run_part(head, frames, "ddim", steps, 1.0)
        rows.append((f"face + head ddim {steps} steps", f"{t / sec:.4f}"))
    t_data = run_part(face, frames, "ddim", 25, 0.5, space="data")
    rows.append(("face ddim 25 steps, data-space reference path", f"{t_data / sec:.4f}"))
    t2 = run_part(face, 2 * frames, "ddim", 50, 0.5)
    t1 = run_part(face, frames, "ddim", 50, 0.5)
    rows.append((f"linearity: face ddim 50 at {2 * sec:g} s / at {sec:g} s", f"{t2 / t1:.2f}x time"))

    print(f"difface engine benchmark: V={vertices} ({vertices * 3} values/frame), {sec:g} s clip = "
          f"{frames} frames, {torch.get_num_threads()} threads, torch {torch.__version__}")
    print(f"{'measure':<52} {'s compute / s audio':>22}")
    for name, value in rows:
        print(f"{name:<52} {value:>22}")

    print()
    for s in ((60.0,) if args.quick else (60.0, 600.0)):
        out = subprocess.run([sys.executable, __file__, "--child-rss", str(s), "--threads", str(args.threads),
                              "--vertices", str(vertices)], capture_output=True, text=True)
        line = out.stdout.strip().splitlines()[-1] if out.returncode == 0 else f"failed: {out.stderr[-200:]}"
        print(f"peak RSS, {s:g} s clip (synthesize: Whisper encoding + face + head): {line}")

    print()
    per_face, once_face = count_flops(face, frames, 0.5)
    per_head, _ = count_flops(head, frames, 1.0)
    rate = matmul_rate(vertices)
    step_time = t_face / 500
    print(f"face: {per_face / 1e9:.3f} GFLOP per guided step at {frames} frames "
          f"({per_face / frames / 1e6:.3f} MFLOP/frame) + {once_face / 1e9:.3f} GFLOP once (final decode); "
          f"measured {step_time * 1e3:.2f} ms/step = {per_face / step_time / 1e9:.1f} GFLOP/s achieved")
    print(f"head: {per_head / 1e9:.4f} GFLOP per step; measured {t_head / 500 * 1e3:.2f} ms/step "
          f"= {per_head / (t_head / 500) / 1e9:.1f} GFLOP/s achieved")
    print(f"machine fp32 matmul on the FC shape [1024 x {vertices * 3}] @ [{vertices * 3} x 64]: {rate:.1f} GFLOP/s")
    data_flops = 2 * 2.0 * frames * vertices * 3 * face.encoder.out_features
    print(f"for scale: sampling in data space would add {data_flops / 1e9:.3f} GFLOP per step for the two "
          f"FC layers alone ({data_flops * 500 / rate / 1e9 / sec:.3f} s per s of audio at that rate)")


if __name__ == "__main__":
    main()
