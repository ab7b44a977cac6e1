"""``difface corpus build``: TTS speech + procedural ground-truth motion for many actors.

Each clip is a pure function of (seed, actor, sentence), so the corpus is byte-identical for a
seed however the clips are spread over worker processes.
"""
from __future__ import annotations

import multiprocessing
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from difface_usd import __version__
from difface_usd.audio_io import resample
from difface_usd.corpus import augment
from difface_usd.corpus.align import boundary_agreement, force_align, pad_silence
from difface_usd.corpus.format import FORMAT, FORMAT_VERSION, SAMPLE_RATE, write_clip_audio, write_clip_motion, write_manifest
from difface_usd.corpus.motion import FPS, clip_motion
from difface_usd.corpus.roster import SPLITS, Actor, make_actors, readings, sentence_pools
from difface_usd.corpus.tts import speak
from difface_usd.errors import OutputError

# espeak-ng's own phoneme events drift by tens of ms; its clips take pocketsphinx's alignment.
ALIGNED_ENGINES = {"espeak"}


def _clip_job(job: tuple) -> dict:
    root, seed, actor_index, actor, sentence_id, text = job
    clip_id = f"{actor.id}_{sentence_id}"
    speech = speak(text, actor.voice)
    audio = resample(speech.audio, speech.sample_rate, SAMPLE_RATE)
    duration = len(audio) / SAMPLE_RATE
    aligned = force_align(audio, text)
    agreement = boundary_agreement(speech.phones, aligned) if aligned else None
    if actor.voice.engine in ALIGNED_ENGINES and aligned:
        phones, timing = pad_silence(aligned, duration), "pocketsphinx"
    else:
        phones, timing = speech.phones, actor.voice.engine
    rng = np.random.default_rng([seed, actor_index, int(sentence_id[1:]), 0xA06])
    spec = augment.choose(rng) if actor.split == "train" else {"kind": "none"}
    audio, phones = augment.apply_timing(audio, SAMPLE_RATE, phones, spec)
    weights, head = clip_motion(phones, audio, SAMPLE_RATE, actor.style, [seed, actor_index, int(sentence_id[1:])])
    audio = augment.apply_level(audio, spec, rng)
    write_clip_audio(root / "audio" / f"{clip_id}.wav", audio)
    write_clip_motion(root / "motion" / f"{clip_id}.npz", weights, head, phones, FPS)
    return {
        "id": clip_id, "actor": actor.id, "voice": actor.voice.id, "engine": actor.voice.engine,
        "sentence": sentence_id, "text": text, "split": actor.split, "fps": FPS,
        "frames": int(len(weights)), "duration": round(len(audio) / SAMPLE_RATE, 6),
        "audio": f"audio/{clip_id}.wav", "motion": f"motion/{clip_id}.npz",
        "timing_source": timing, "augmentation": spec,
        "alignment_check": agreement, "unknown_tts_labels": sorted(set(speech.unknown_labels)),
    }


def _summary(clips: list[dict]) -> dict:
    out = {"clips": len(clips), "duration_s": round(sum(c["duration"] for c in clips), 3), "splits": {}, "alignment": {}}
    for clip in clips:
        split = out["splits"].setdefault(clip["split"], {"clips": 0, "duration_s": 0.0})
        split["clips"] += 1
        split["duration_s"] = round(split["duration_s"] + clip["duration"], 3)
    for engine in sorted({c["engine"] for c in clips}):
        checks = [c["alignment_check"] for c in clips if c["engine"] == engine and c["alignment_check"]]
        if checks:
            out["alignment"][engine] = {
                "clips_aligned": len(checks),
                "median_start_diff_ms": round(float(np.median([c["median_ms"] for c in checks])), 2),
                "within_30ms": round(float(np.mean([c["within_30ms"] for c in checks])), 4),
                "matched_phone_fraction": round(sum(c["matched"] for c in checks) / max(1, sum(c["phones"] for c in checks)), 4),
            }
    return out


def build_corpus(out: str | Path, seed: int = 0, actors: int = 12, sentences: int = 40, unseen_actors: int = 1,
                 workers: int = 2, progress=None) -> dict:
    """Generate the corpus into ``out``; returns the manifest (also written as manifest.json)."""
    root = Path(out)
    try:   # fail before any speech is synthesized
        for folder in (root / "audio", root / "motion"):
            folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{root}: cannot create the corpus folder ({exc.strerror})") from exc
    cast: list[Actor] = make_actors(seed, actors, unseen_actors)
    pools = sentence_pools(seed, sentences)
    jobs = [(root, seed, i, actor, sid, text)
            for i, actor in enumerate(cast) for sid, text in readings(actor, pools, sentences, seed, i)]
    started = time.monotonic()
    clips = []
    if workers > 1:
        with multiprocessing.get_context("spawn").Pool(workers) as pool:
            for done, clip in enumerate(pool.imap(_clip_job, jobs), 1):
                clips.append(clip)
                if progress:
                    progress(done, len(jobs))
    else:
        for done, job in enumerate(jobs, 1):
            clips.append(_clip_job(job))
            if progress:
                progress(done, len(jobs))
    clips.sort(key=lambda c: c["id"])
    manifest = {
        "format": FORMAT, "format_version": FORMAT_VERSION, "generator": f"difface-usd {__version__}",
        "seed": seed, "fps": FPS, "sample_rate": SAMPLE_RATE,
        "splits": {split: sorted(a.id for a in cast if a.split == split) for split in SPLITS},
        "actors": {a.id: {"voice": asdict(a.voice), "voice_id": a.voice.id, "style": a.style.to_dict(), "split": a.split}
                   for a in cast},
        "sentences": {sid: {"text": text, "split": split} for split, pool in pools.items() if split != "unseen_voice"
                      for sid, text in pool},
        "summary": _summary(clips),
        "clips": clips,
    }
    write_manifest(root, manifest)
    manifest["build_seconds"] = round(time.monotonic() - started, 1)   # reported, not stored: not reproducible
    return manifest
