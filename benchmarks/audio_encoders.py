"""Audio-encoder speed (seconds of compute per second of audio) and Whisper parity with CTranslate2.

    .venv/bin/python benchmarks/audio_encoders.py [--wav speech.wav] [--lengths 10,60,600] [--threads 2]

Without ``--wav`` the input is a deterministic speech-like signal (harmonic bursts with gaps),
tiled to each length. Caches are bypassed: every figure is a cold ``encoder.encode`` call.
"""
from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from helpers_audio import babble  # noqa: E402  (the same signal the audio tests use)


def parity(samples: np.ndarray, sr: int) -> str:
    try:
        import ctranslate2
    except ImportError:
        return "ctranslate2 not installed: parity skipped"
    from difface_usd.audio_io import resample
    from difface_usd.engine.audio.features import whisper_log_mel
    from difface_usd.engine.audio.whisper import WhisperTinyEnEncoder, default_model_path

    mel = whisper_log_mel(resample(samples[: 30 * sr], sr, 16000), pad_to=480000)[None]
    ref = np.array(ctranslate2.models.Whisper(str(default_model_path().parent), device="cpu",
                                              compute_type="float32", intra_threads=torch.get_num_threads())
                   .encode(ctranslate2.StorageView.from_array(np.ascontiguousarray(mel))))
    with torch.inference_mode():
        ours = WhisperTinyEnEncoder().network(torch.from_numpy(mel)).numpy()
    return (f"whisper-tiny.en vs CTranslate2 (30 s window): max |diff| {np.abs(ours - ref).max():.2e}, "
            f"max |feature| {np.abs(ref).max():.2f}, correlation {np.corrcoef(ours.ravel(), ref.ravel())[0, 1]:.9f}")


def bf16_probe(samples: np.ndarray, sr: int) -> str:
    """Would bfloat16 autocast (AMX) be worth offering? Speed and agreement on four 30 s windows."""
    from difface_usd.audio_io import resample
    from difface_usd.engine.audio.features import whisper_log_mel
    from difface_usd.engine.audio.whisper import WhisperTinyEnEncoder

    x16 = resample(np.tile(samples, int(np.ceil(120 * sr / len(samples))))[: 120 * sr], sr, 16000)
    mel = torch.from_numpy(whisper_log_mel(x16))
    batch = torch.stack([mel[:, i * 3000:(i + 1) * 3000] for i in range(4)])
    net = WhisperTinyEnEncoder().network
    timings = {}
    with torch.inference_mode():
        for name, ctx in (("float32", torch.autocast("cpu", enabled=False)),
                          ("bfloat16", torch.autocast("cpu", dtype=torch.bfloat16))):
            with ctx:
                net(batch[:1])                                          # warm-up
                start = time.perf_counter()
                out = net(batch).float()
                timings[name] = (time.perf_counter() - start, out)
    (t32, ref), (t16, low) = timings["float32"], timings["bfloat16"]
    return (f"bf16 autocast on 4 x 30 s windows: {t16:.2f} s vs float32 {t32:.2f} s ({t32 / t16:.1f}x), "
            f"max |diff| {(low - ref).abs().max():.2f}, correlation "
            f"{np.corrcoef(low.numpy().ravel(), ref.numpy().ravel())[0, 1]:.6f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--wav", help="speech to use (tiled to each length); default: synthetic")
    ap.add_argument("--lengths", default="10,60,600", help="clip lengths in seconds")
    ap.add_argument("--encoders", default="logmel,whisper-tiny.en")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--bf16", action="store_true", help="also probe bfloat16 autocast for Whisper")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from difface_usd.audio_io import load_audio, n_model_frames
    from difface_usd.engine.audio import get_encoder

    if args.wav:
        base, sr = load_audio(args.wav)
    else:
        sr = 16000
        base = babble(sr, 30.0)
    print(parity(base, sr))
    if args.bf16:
        print(bf16_probe(base, sr))
    print(f"threads={torch.get_num_threads()} input={'synthetic' if not args.wav else args.wav} sr={sr}")
    print(f"{'encoder':18s} {'audio s':>8s} {'compute s':>10s} {'s per s':>8s} {'peak RSS MiB':>13s}")
    for name in args.encoders.split(","):
        encoder = get_encoder(name)
        encoder.encode(base[: sr], sr, 30)                      # load weights outside the timing
        for seconds in (float(s) for s in args.lengths.split(",")):
            x = np.tile(base, int(np.ceil(seconds * sr / len(base))))[: int(seconds * sr)]
            start = time.perf_counter()
            feats = encoder.encode(x, sr, n_model_frames(len(x), sr, args.fps))
            took = time.perf_counter() - start
            peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
            print(f"{name:18s} {seconds:8.0f} {took:10.2f} {took / seconds:8.4f} {peak:13.0f}   {tuple(feats.shape)}")


if __name__ == "__main__":
    main()
