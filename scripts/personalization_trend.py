"""The paper's Table 3b trend on a held-out synthetic actor: error on unseen sentences for the
generalised face model and for models personalised on takes of growing length.

The actor is one the shipped models never saw: a new speaking-style draw and the corpus' held-out
voice (``roster.UNSEEN_VOICE``), reading sentences generated with a seed no corpus uses. Each take
(``--takes``, seconds) is sentences of that actor joined end to end, written as a USD take file
(time-sampled points of the default head + a SpatialAudio prim) and fed to ``personalize``
exactly as a studio's take would be. Printed: Lip-Sync, LVE (mm) and closure rate on
``--test`` unseen sentences, DDIM ``--eval-steps``.

    .venv/bin/python scripts/personalization_trend.py --out /tmp/trend                 # full
    .venv/bin/python scripts/personalization_trend.py --out /tmp/t --tiny               # CI size
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

SEED = 9173              # sentences and style of the held-out actor (no corpus build uses it)


def actor_clips(n_sentences: int, offset: int):
    """(audio 16 kHz, phones, vertices [F, V, 3] at 30 fps) per sentence of the held-out actor."""
    from difface_usd.assets import default_head
    from difface_usd.audio_io import resample
    from difface_usd.corpus.format import SAMPLE_RATE
    from difface_usd.corpus.motion import FPS, clip_motion
    from difface_usd.corpus.roster import UNSEEN_VOICE, _voice
    from difface_usd.corpus.sentences import generate_sentences
    from difface_usd.corpus.style import SpeakingStyle
    from difface_usd.corpus.tts import speak

    rng = np.random.default_rng([SEED, 0xAC7])
    voice, style = _voice(UNSEEN_VOICE, rng), SpeakingStyle.sample(rng)
    head = default_head()
    texts = generate_sentences(offset + n_sentences, SEED)[offset:]
    clips = []
    for i, text in enumerate(texts):
        speech = speak(text, voice)
        audio = resample(speech.audio, speech.sample_rate, SAMPLE_RATE)
        weights, _ = clip_motion(speech.phones, audio, SAMPLE_RATE, style, [SEED, offset + i])
        clips.append((audio, speech.phones, head.pose(weights).astype(np.float32), FPS))
    return clips


def write_take(path: Path, clips, seconds: float) -> Path:
    """Sentences joined until ``seconds`` of take, as a USD take file."""
    import soundfile as sf

    from difface_usd.assets import default_head
    from difface_usd.corpus.format import SAMPLE_RATE
    from difface_usd.stage.take import write_take as write_usd_take

    audio, frames, fps = [], [], clips[0][3]
    for clip_audio, _, verts, _ in clips:
        n = min(len(verts), int(len(clip_audio) / SAMPLE_RATE * fps))
        audio.append(clip_audio[: int(round(n / fps * SAMPLE_RATE))])
        frames.append(verts[:n])
        if sum(len(f) for f in frames) >= seconds * fps:
            break
    n = int(round(seconds * fps))
    if sum(len(f) for f in frames) < n:
        raise SystemExit(f"{path}: the sentences hold {sum(len(f) for f in frames) / fps:.1f} s, not {seconds:g} s; "
                         "raise --sentences")
    verts = np.concatenate(frames)[:n]
    wav = np.concatenate(audio)[: int(round(len(verts) / fps * SAMPLE_RATE))]
    sf.write(str(path.with_suffix(".wav")), wav, SAMPLE_RATE)
    head = default_head()
    write_usd_take(path, vertices=verts, faces=head.faces, tcps=fps, audio=str(path.with_suffix(".wav")),
                   rest=head.points)
    return path


def score(model, style, test, eval_steps: int) -> dict:
    from difface_usd import metrics
    from difface_usd.corpus.format import SAMPLE_RATE
    from difface_usd.engine.api import synthesize
    from difface_usd.evaluation import default_regions

    regions = default_regions(test[0][2].shape[1])
    sync, lve, closure = [], [], []
    for audio, phones, verts, fps in test:
        face = synthesize((audio, SAMPLE_RATE), model=model, style=style, parts=("face",), sampler="ddim",
                          steps=eval_steps, seed=0).face[0]
        n = min(len(face), len(verts))
        sync.append(metrics.lip_sync_dtw(verts[:n], face[:n], regions.upper, regions.lower))
        lve.append(metrics.lip_vertex_error(verts[:n], face[:n], regions.lips))
        closure.append(metrics.bilabial_closure_rate(face[:n], regions.upper, regions.lower, phones, fps))
    return {"lipSyncMm": round(float(np.mean(sync)), 3), "lveMm": round(float(np.mean(lve)), 3),
            "closure": round(float(np.nanmean(closure)), 3) if not np.all(np.isnan(closure)) else None}


def _row_text(r: dict) -> str:
    closure = f"{r['closure']:.3f}" if r["closure"] is not None else "-"
    return f"{r['model']:<22} {r['lipSyncMm']:>11.3f} {r['lveMm']:>8.3f} {closure:>8}"


def run(args, report=lambda row: None) -> list[dict]:
    from difface_usd.engine.api import load_models
    from difface_usd.personalize import PersonalizeRequest, personalize

    out = Path(args.out).absolute()
    out.mkdir(parents=True, exist_ok=True)
    takes = [float(s) for s in args.takes.split(",")]
    per_take = actor_clips(args.sentences, 0)
    test = actor_clips(args.test, args.sentences)
    rows = [{"model": "generalised", "takeSeconds": 0, **score(load_models(None), None, test, args.eval_steps)}]
    report(rows[-1])
    for seconds in takes:
        take = write_take(out / f"take_{seconds:g}s.usda", per_take, seconds)
        summary = personalize(PersonalizeRequest([str(take)], str(out / f"model_{seconds:g}s"), name="heldout",
                                                 steps=args.steps, mode=args.mode, eval_steps=args.eval_steps))
        rows.append({"model": f"personalised {seconds:g} s", "takeSeconds": seconds,
                     **score(load_models(summary.model), "heldout", test, args.eval_steps)})
        report(rows[-1])
    return rows


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True)
    parser.add_argument("--takes", default="5,15,30,60", help="Take lengths, seconds.")
    parser.add_argument("--sentences", type=int, default=30, help="Sentences to draw takes from.")
    parser.add_argument("--test", type=int, default=10, help="Unseen sentences to score on.")
    parser.add_argument("--steps", type=int, default=300, help="Fine-tuning steps per take.")
    parser.add_argument("--mode", default="style+decoder")
    parser.add_argument("--eval-steps", type=int, default=25)
    parser.add_argument("--tiny", action="store_true", help="CI size: one 3.5 s take, 2 steps, 1 test sentence.")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.tiny:
        args.takes, args.sentences, args.test, args.steps, args.eval_steps = "3.5", 2, 1, 2, 2
    if args.json:
        print(json.dumps(run(args), indent=2))
        return 0
    print(f"{'model':<22} {'Lip-Sync mm':>11} {'LVE mm':>8} {'closure':>8}", flush=True)
    run(args, report=lambda row: print(_row_text(row), flush=True))      # each row as soon as it is measured
    return 0


if __name__ == "__main__":
    sys.exit(main())
