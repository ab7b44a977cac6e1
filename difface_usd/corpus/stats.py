"""Figures about a built corpus: size, duration per split, timing agreement, ground-truth closures."""
from __future__ import annotations

from collections import Counter
from pathlib import Path

import numpy as np

from difface_usd.assets import default_head
from difface_usd.corpus.format import read_clip_motion, read_manifest
from difface_usd.metrics import bilabial_closure_rate, lip_aperture


def corpus_stats(root: str | Path) -> dict:
    root = Path(root)
    manifest = read_manifest(root)
    head = default_head()
    upper, lower = head.regions["lip_upper_mid"], head.regions["lip_lower_mid"]
    out = {"summary": manifest["summary"], "bytes_on_disk": sum(p.stat().st_size for p in root.rglob("*") if p.is_file()),
           "augmentation": dict(Counter(c["augmentation"]["kind"] for c in manifest["clips"])),
           "timing_source": dict(Counter(c["timing_source"] for c in manifest["clips"])),
           "closure": {}}
    per_split: dict[str, list[float]] = {}
    max_aperture: dict[str, list[float]] = {}
    head_degrees = []
    for clip in manifest["clips"]:
        motion = read_clip_motion(root / clip["motion"])
        verts = head.pose(motion["weights"])
        rate = bilabial_closure_rate(verts, upper, lower, motion["phones"], float(motion["fps"]))
        if np.isfinite(rate):
            per_split.setdefault(clip["split"], []).append(rate)
        max_aperture.setdefault(clip["split"], []).append(float(lip_aperture(verts, upper, lower).max()))
        head_degrees.append(np.degrees(np.linalg.norm(motion["head"], axis=1)))
    for split, rates in sorted(per_split.items()):
        out["closure"][split] = {"clips": len(rates), "mean_pbm_closure_rate": round(float(np.mean(rates)), 4),
                                 "median_max_aperture_mm": round(float(np.median(max_aperture[split])), 2)}
    angles = np.concatenate(head_degrees) if head_degrees else np.zeros(1)
    out["head_rotation_deg"] = {"median": round(float(np.median(angles)), 2),
                                "p95": round(float(np.percentile(angles, 95)), 2), "max": round(float(angles.max()), 2)}
    return out


def style_ambiguity(root: str | Path, split: str = "test", clips: int | None = None) -> dict:
    """How much of Lip-Sync no style-free model can remove: each clip's own phone timeline re-animated
    with the style of every train actor, DTW Lip-Sync (mm) against the clip's ground truth.

    The timeline is audible, the actor's style is not; so this is a floor for a model that hears
    the clip but never saw its actor (the corpus issue asks Lip-Sync at s = 1 to be at most half the
    unconditional figure, which needs this floor well below that).
    """
    from difface_usd.corpus.rig import speech_weights
    from difface_usd.corpus.style import SpeakingStyle
    from difface_usd.metrics import dtw_distance

    root = Path(root)
    manifest = read_manifest(root)
    head = default_head()
    upper, lower = head.regions["lip_upper_mid"], head.regions["lip_lower_mid"]
    train_styles = [SpeakingStyle(**a["style"]) for a in manifest["actors"].values() if a["split"] == "train"]
    chosen = [c for c in manifest["clips"] if c["split"] == split and c["augmentation"]["kind"] == "none"]
    chosen = chosen[:clips] if clips else chosen
    if not chosen or not train_styles:
        raise ValueError(f"{root}: no unaugmented '{split}' clips or no train actors")

    def aperture(weights):
        return lip_aperture(head.pose(np.clip(weights, 0.0, 1.0)), upper, lower)

    floors = []
    for clip in chosen:
        motion = read_clip_motion(root / clip["motion"])
        truth = aperture(motion["weights"])
        fps = float(motion["fps"])
        per_style = [dtw_distance(truth, aperture(speech_weights(motion["phones"], len(truth), fps, style,
                                                                 np.random.default_rng(0)))) / len(truth)
                     for style in train_styles]
        floors.append(float(np.mean(per_style)))
    return {"split": split, "clips": len(chosen), "train_styles": len(train_styles),
            "lip_sync_floor_mm": round(float(np.mean(floors)), 3)}
