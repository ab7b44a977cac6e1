"""Where the head model's rotation bias comes from, measured (issue 13).

    .venv/bin/python scripts/head_probe.py --data /work/corpus [--model DIR] [--limit 20] [--out FILE.json]
        [--only splits,gain,trajectory,long,actors,voices,pieces] [--long-seconds 60,600]

Prints and writes (``--out``) four measurements:

* ``splits``: per-axis mean / std / range of the generated head rotation (degrees; x nod, y turn,
  z tilt) beside the ground truth's, on the test and unseen-voice splits, for the model's default
  sampling and for variants that isolate one candidate cause each: guidance s = 0 and s = 1,
  DDIM-50 instead of DDPM-500, the training-data box off.
* ``gain``: the x0 the network predicts from ``a x0 + s eps`` when x0 is a constant offset ``c`` on
  one axis (no audio). A denoiser that holds a level returns ``c`` at low noise; a gain above 1 is
  a loop that every ancestral step feeds.
* ``trajectory``: mean (normalised units) of x_t and of the predicted x0 along a DDPM-500 chain.
* ``long``: per-minute mean rotation on lines of test-split speech joined to ``--long-seconds``.
* ``actors`` (only when asked for): the ground truth's per-axis std of each actor.
* ``voices`` (only when asked for): per actor of every split, the generated head's per-axis std
  beside the ground truth's on ``--limit`` of its clips (default sampling, seed = clip index), the
  actor's head style from the corpus manifest where there is one, and the generated std on the
  same clips with the audio at half and twice the level, and (actors of the held-out splits) the
  ground truth made again with the training actors' average head style: does the model read an
  actor's style off its voice, does the unseen voice's spread follow its level, and what would a
  head that moved every voice like the average actor score?
* ``pieces`` (only when asked for): each 15 s piece of the 60 s line sampled on its own.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys

import numpy as np
import torch

from difface_usd import evaluation, metrics
from difface_usd.atomic import write_text
from difface_usd.datasets import open_dataset

VARIANTS = {   # name -> synthesize() options (None: the model's default) and whether the box is on
    "default": ({}, True),
    "s=0": ({"guidance": 0.0}, True),
    "s=1": ({"guidance": 1.0}, True),
    "ddim-50": ({"sampler": "ddim", "steps": 50}, True),
    "no box": ({}, False),
}


def pooled(tracks: list[np.ndarray], fps: float) -> dict:
    """Per axis: the mean over clips of each clip's mean, std and range (degrees), and of its drift
    (degrees per minute); ``first`` = the mean first frame."""
    stats = [metrics.head_statistics(t, fps) for t in tracks]
    out = {k: np.mean([s[k] for s in stats], axis=0).round(2).tolist() for k in stats[0]}
    out["first"] = [round(float(v), 2) for v in np.degrees(np.mean([t[0] for t in tracks], axis=0, dtype=np.float64))]
    return out


def split_stats(models, data: str, split: str, limit: int, variants: list[str]) -> dict:
    from difface_usd.engine.api import Models, synthesize

    dataset = open_dataset(data, split=split)
    n = min(limit, len(dataset))
    clips = [dataset[i] for i in range(n)]
    fps = models.head.fps
    out = {"clips": n, "ground_truth": pooled([c.head.astype(np.float64) for c in clips], fps)}
    for name in variants:
        options, box = VARIANTS[name]
        head = models.head if box else dataclasses.replace(models.head, bounds=None)
        chosen = Models(head=head, source=models.source)
        tracks = [synthesize((c.audio, c.sample_rate), model=chosen, seed=i, parts=("head",), **options).head[0]
                  for i, c in enumerate(clips)]
        out[name] = pooled(tracks, fps)
        print(split, name, out[name], flush=True)
    return out


@torch.inference_mode()
def offset_gain(head, axis: int = 1, frames: int = 150, samples: int = 16) -> dict:
    from difface_usd.engine.diffusion import NoiseSchedule

    schedule = NoiseSchedule(head.config["diffusion"]["n_steps"])
    cond = head.model.condition(None, frames).batched(samples)
    gen = torch.Generator().manual_seed(1)
    rows = {}
    for t in (450, 300, 200, 100, 50, 20):
        a, s = (float(v[0]) for v in schedule.q_coefficients(np.array([t])))
        row = {}
        for c in (0.0, 1.0, 2.0, 4.0):
            x0 = torch.zeros(samples, frames, 3)
            x0[..., axis] = c
            x_t = a * x0 + s * torch.randn(x0.shape, generator=gen)
            row[f"{c:g}"] = round(float(head.model(x_t, torch.tensor([t]), cond)[..., axis].mean()), 3)
        rows[str(t)] = row
    return {"axis": axis, "frames": frames, "samples": samples, "x0_hat_mean_by_t_and_offset": rows}


@torch.inference_mode()
def trajectory(head, frames: int = 150, samples: int = 8) -> list[dict]:
    from difface_usd.engine.diffusion import NoiseSchedule, make_scheduler
    from difface_usd.engine.sampling import Clip, SamplingPlan, sample_many

    clip = Clip(head.model.condition(None, frames), torch.Generator().manual_seed(0))
    plan = SamplingPlan(make_scheduler("ddpm", NoiseSchedule(head.config["diffusion"]["n_steps"])), steps=500,
                        guidance=0.0, samples=samples, bounds=head.bounds, space="data")
    rows = []

    def look(i, step, h, state):
        if i % 50 == 0 or i == plan.steps - 1:
            rows.append({"t": step.t, "x_t_mean": _rounded(state.x.mean((0, 1))),
                         "x0_hat_mean": _rounded(head.model.decode_frames(h).mean((0, 1)))})

    sample_many(head.model, [clip], plan, inspect=look)
    return rows


def actor_spread(data: str) -> dict:
    """Ground truth only: per actor (and split) the mean over its clips of each clip's per-axis std
    (degrees). How much head motion an actor makes is part of its style, which the audio does not carry."""
    dataset = open_dataset(data, split="all")
    per_actor: dict[str, list] = {}
    for i in range(len(dataset)):
        clip = dataset[i]
        key = f"{clip.meta['split']}/{clip.subject}"
        per_actor.setdefault(key, []).append(metrics.head_statistics(clip.head, clip.fps)["std"])
    return {k: [round(float(v), 2) for v in np.mean(stds, axis=0)] for k, stds in sorted(per_actor.items())}


LEVELS = (0.5, 2.0)       # ``voices``: audio gains the unseen voice is also sampled at


def voice_spread(models, data: str, limit: int) -> dict:
    """Per actor (``split/actor``): the mean over ``limit`` clips of the generated and ground-truth
    per-axis std (degrees), the style's ``head_amplitude`` / ``head_drift`` (corpus manifest), and
    for unseen-voice actors the generated std at each of LEVELS. For the actors whose audio was
    not augmented (all but train), also the ground truth made again by the corpus' generator with
    the actor's style (``ground_truth_regenerated``: equal to ``ground_truth``, a check) and with the
    training actors' average head style (``ground_truth_average_style``): what a head that moved
    every voice like the average actor should match."""
    from pathlib import Path

    from difface_usd.engine.api import synthesize

    manifest = Path(data) / "manifest.json"
    styles = json.loads(manifest.read_text())["actors"] if manifest.is_file() else {}
    dataset = open_dataset(data, split="all")
    clips: dict[str, list[int]] = {}
    for i in range(len(dataset)):
        clip = dataset[i]
        clips.setdefault(f"{clip.meta['split']}/{clip.subject}", []).append(i)

    def spread(clip, index: int, gain: float = 1.0) -> np.ndarray:
        audio = (clip.audio * gain).astype(np.float32)
        head = synthesize((audio, clip.sample_rate), model=models, seed=index, parts=("head",)).head[0]
        return metrics.head_statistics(head.astype(np.float64), clip.fps)["std"]

    train = [a["style"] for a in styles.values() if a.get("split") == "train"]
    average = {k: float(np.mean([t[k] for t in train])) for k in ("head_amplitude", "head_drift")} if train else None
    out = {}
    for key, ids in sorted(clips.items()):
        chosen = [dataset[i] for i in ids[:limit]]
        style = styles.get(key.split("/")[1], {}).get("style", {})
        row = {"clips": len(chosen),
               "generated": np.mean([spread(c, i) for c, i in zip(chosen, ids)], axis=0).round(2).tolist(),
               "ground_truth": np.mean([metrics.head_statistics(c.head, c.fps)["std"] for c in chosen], axis=0).round(2).tolist(),
               "head_amplitude": style.get("head_amplitude"), "head_drift": style.get("head_drift")}
        if average and style and not key.startswith("train/"):      # train clips' audio was augmented after
            seed = json.loads(manifest.read_text())["seed"]
            own, mean = zip(*(_regenerated(c, style, average, seed) for c in chosen))
            stored = [metrics.head_statistics(c.head, c.fps)["std"] for c in chosen]
            if not np.allclose(own, stored, atol=1e-3):    # the counterfactual is only as good as this
                raise SystemExit(f"{key}: the corpus generator does not reproduce the stored head motion")
            row["ground_truth_regenerated"] = np.mean(own, axis=0).round(2).tolist()
            row["ground_truth_average_style"] = np.mean(mean, axis=0).round(2).tolist()
        if key.startswith("unseen_voice/"):
            for gain in LEVELS:
                row[f"generated_at_gain_{gain:g}"] = np.mean([spread(c, i, gain) for c, i in zip(chosen, ids)],
                                                              axis=0).round(2).tolist()
        out[key] = row
        print("voice", key, json.dumps(row), flush=True)
    return out


def _regenerated(clip, style: dict, average: dict, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Per-axis std (degrees) of a corpus clip's head motion made again by the corpus' own generator
    (``corpus.motion.clip_motion``, the clip's seed ``[seed, actor index, sentence]``): with the
    actor's style (it must reproduce the stored ground truth) and with the training actors'
    ``average`` head amplitude and drift (the same audio and the same random wander)."""
    from difface_usd.corpus.motion import clip_motion
    from difface_usd.corpus.style import SpeakingStyle

    own = SpeakingStyle(**style)
    key = [seed, int(clip.subject.removeprefix("actor")), int(clip.meta["sentence"][1:])]
    heads = [clip_motion(clip.meta["phonemes"], clip.audio, clip.sample_rate, s, key)[1]
             for s in (own, dataclasses.replace(own, **average))]
    return tuple(metrics.head_statistics(h.astype(np.float64), clip.fps)["std"] for h in heads)


def pieces_alone(models, data: str, seconds: float = 60.0, piece_s: float = 15.0) -> list[dict]:
    """Each ``piece_s`` piece of the joined ``seconds`` test line sampled alone: per-axis mean and std
    (degrees), to compare with the same piece's window mean inside the long line (``long``)."""
    from difface_usd.engine.api import synthesize

    audio, sr = evaluation.joined_speech(open_dataset(data, split="test"), seconds)
    rows = []
    for start in np.arange(0.0, seconds, piece_s):
        piece = audio[int(start * sr): int((start + piece_s) * sr)]
        head = np.degrees(synthesize((piece, sr), model=models, seed=0, parts=("head",)).head[0].astype(np.float64))
        rows.append({"start_s": float(start), "mean": [round(float(v), 2) for v in head.mean(0)],
                     "std": [round(float(v), 2) for v in head.std(0)]})
        print("piece", rows[-1], flush=True)
    return rows


def _rounded(values: torch.Tensor) -> list[float]:
    return [round(float(v), 3) for v in values]


def long_lines(models, data: str, seconds: list[float]) -> dict:
    """Per-window means of lines of test-split speech (60 s windows from 2 minutes on, else 15 s)."""
    test = open_dataset(data, split="test")
    out = {}
    for sec in seconds:
        out[f"{sec:g}"] = evaluation.long_line_head(models, test, sec, window_s=60.0 if sec >= 120 else 15.0)
        print(f"long {sec:g}s", out[f"{sec:g}"], flush=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True)
    ap.add_argument("--model", default=None, help="model folder with head.* (default: the shipped models)")
    ap.add_argument("--limit", type=int, default=20, help="clips per split")
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--only", default="splits,gain,trajectory,long")
    ap.add_argument("--long-seconds", default="60,600")
    ap.add_argument("--out", default=None, help="write the figures as JSON here")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)

    from difface_usd.engine.api import load_models

    models = load_models(args.model)
    only = set(args.only.split(","))
    result = {"command": "python scripts/head_probe.py " + " ".join(argv if argv is not None else sys.argv[1:]),
              "head_sha256": models.head.sha256}
    if "gain" in only:
        result["gain"] = offset_gain(models.head)
        print("gain", json.dumps(result["gain"]), flush=True)
    if "trajectory" in only:
        result["trajectory"] = trajectory(models.head)
        print("trajectory", json.dumps(result["trajectory"]), flush=True)
    if "actors" in only:
        result["actors"] = actor_spread(args.data)
        print("actors", json.dumps(result["actors"]), flush=True)
    if "voices" in only:
        result["voices"] = voice_spread(models, args.data, args.limit)
    if "splits" in only:
        result["splits"] = {split: split_stats(models, args.data, split, args.limit, args.variants.split(","))
                            for split in ("test", "unseen_voice")}
    if "pieces" in only:
        result["pieces"] = pieces_alone(models, args.data)
    if "long" in only:
        result["long"] = long_lines(models, args.data, [float(s) for s in args.long_seconds.split(",")])
    if args.out:
        write_text(args.out, json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
