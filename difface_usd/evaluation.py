"""Evaluate a model on a dataset split: synthesize every clip, score it with ``difface_usd.metrics``.

Behind ``difface eval``. The engine is imported lazily (through ``difface_usd.synthesize``), so
this module itself needs only numpy. Metric definitions: docs/metrics.md.
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from difface_usd import metrics
from difface_usd.datasets.base import Clip, MotionDataset
from difface_usd.errors import DatasetError, TopologyError

REGION_NAMES = ("lips", "lip_upper_mid", "lip_lower_mid")
# metric key -> (label, unit) in the order reports print them
METRICS = {
    "lip_sync_mm": ("Lip-Sync (DTW)", "mm"),
    "lve_mm": ("LVE (max L2)", "mm"),
    "closure_rate": ("Bilabial closure", "fraction"),
    "open_vowel_rate": ("Open vowels", "fraction"),
    "div_l_mm": ("Div^L", "mm"),
    "ba": ("BA", "0..1"),
    "ba_gt": ("BA of ground truth", "0..1"),
    "div_h_deg": ("Div^H", "degrees"),
}
# head rotation statistics (metrics.head_statistics), each beside the ground truth's:
# "head_<stat>_<axis>" and "head_<stat>_<axis>_gt", degrees (drift: degrees per minute)
HEAD_STATS = {"mean": "mean", "std": "std", "range": "range", "drift_per_min": "drift/min"}
HEAD_METRICS = {f"head_{stat}_{axis}{gt}": (f"{label} {axis}{' (GT)' if gt else ''}",
                                            "deg/min" if stat == "drift_per_min" else "degrees")
                for stat, label in HEAD_STATS.items() for axis in metrics.HEAD_AXES for gt in ("", "_gt")}


@dataclass
class Regions:
    lips: np.ndarray
    upper: np.ndarray
    lower: np.ndarray


def load_regions(path: str | Path) -> Regions:
    """Lip regions from a ``.json`` (name -> vertex ids) or ``.npz`` (arrays or ``region_<name>``)."""
    path = Path(path)
    try:
        if path.suffix == ".json":
            data = json.loads(path.read_text())
        else:
            with np.load(path, allow_pickle=False) as npz:
                data = {k.removeprefix("region_"): npz[k] for k in npz.files}
    except (OSError, ValueError) as exc:
        raise DatasetError(f"{path}: cannot read lip regions ({exc})") from exc
    missing = [n for n in REGION_NAMES if n not in data]
    if missing:
        raise DatasetError(f"{path}: lip regions file lacks {', '.join(missing)}")
    return Regions(*(np.asarray(data[n], dtype=np.int64) for n in REGION_NAMES))


def default_regions(n_vertices: int) -> Regions | None:
    """The default head's lip regions when the topology is the default head's, else ``None``."""
    from difface_usd.assets import default_head

    head = default_head()
    if len(head.points) != n_vertices:
        return None
    return Regions(*(np.asarray(head.regions[n], dtype=np.int64) for n in REGION_NAMES))


def score_clip(clip: Clip, face: np.ndarray | None, head: np.ndarray | None, fps: float,
               regions: Regions | None) -> dict[str, float]:
    """Metrics for one clip from ``[K, F, V, 3]`` face and ``[K, F, 3]`` head samples (either may be None).

    Generated and ground-truth tracks are compared on their common frames (they can differ by a
    frame where the dataset's track is not exactly ``round(duration * fps)`` long).
    """
    out: dict[str, float] = {}
    if face is not None and clip.vertices is not None and regions is not None:
        n = min(face.shape[1], clip.vertices.shape[0])
        gt = clip.vertices[:n]
        out["lip_sync_mm"] = float(np.mean([metrics.lip_sync_dtw(gt, s[:n], regions.upper, regions.lower)
                                            for s in face]))
        out["lve_mm"] = float(np.mean([metrics.lip_vertex_error(gt, s[:n], regions.lips) for s in face]))
        if clip.meta.get("phonemes"):
            out["closure_rate"] = float(np.nanmean([
                metrics.bilabial_closure_rate(s, regions.upper, regions.lower, clip.meta["phonemes"], fps)
                for s in face]))
            out["open_vowel_rate"] = _mean_or_nan([
                metrics.open_vowel_rate(s, regions.upper, regions.lower, clip.meta["phonemes"], fps) for s in face])
        if len(face) > 1:
            out["div_l_mm"] = metrics.lip_diversity(face, regions.lips)
    if head is not None and clip.head is not None and clip.audio is not None:
        out["ba"] = float(np.nanmean([metrics.head_beat_alignment(s, clip.audio, clip.sample_rate, fps)
                                      for s in head]))
        out["ba_gt"] = metrics.head_beat_alignment(clip.head, clip.audio, clip.sample_rate, fps)
        if len(head) > 1:
            out["div_h_deg"] = metrics.head_diversity(head)
        n = min(head.shape[1], len(clip.head))
        out.update(head_scores(head[:, :n], clip.head[:n], fps))
    return out


def head_scores(samples: np.ndarray, gt: np.ndarray, fps: float) -> dict[str, float]:
    """The ``HEAD_METRICS`` of one clip: statistics of ``[K, F, 3]`` samples (mean over samples)
    and of the ground-truth track."""
    out = {}
    gen = [metrics.head_statistics(s, fps) for s in samples]
    truth = metrics.head_statistics(gt, fps)
    for stat in HEAD_STATS:
        for a, axis in enumerate(metrics.HEAD_AXES):
            out[f"head_{stat}_{axis}"] = float(np.mean([g[stat][a] for g in gen]))
            out[f"head_{stat}_{axis}_gt"] = float(truth[stat][a])
    return out


def _mean_or_nan(values: list[float]) -> float:
    finite = [v for v in values if not math.isnan(v)]
    return float(np.mean(finite)) if finite else float("nan")


@dataclass
class Report:
    guidance: float | None
    clips: list[dict] = field(default_factory=list)   # {"id": ..., metric: value}

    def summary(self) -> dict[str, float]:
        """Mean of each metric over the clips that have it (NaN entries skipped)."""
        out = {}
        for key in (*METRICS, *HEAD_METRICS):
            values = [c[key] for c in self.clips if key in c and not math.isnan(c[key])]
            if values:
                out[key] = float(np.mean(values))
        return out

    def as_dict(self) -> dict:
        """JSON-ready: undefined per-clip values (NaN, e.g. no audio beats) become ``None``."""
        clips = [{k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in c.items()}
                 for c in self.clips]
        return {"guidance": self.guidance, "clips": clips, "summary": self.summary(), "n_clips": len(clips)}


def evaluate(model, dataset: MotionDataset, *, guidance: float | None = None, samples: int = 1,
             steps: int | None = None, sampler: str | None = None, seed: int = 0,
             regions: Regions | None = None, limit: int | None = None,
             progress: Callable[[int, int], None] | None = None) -> Report:
    """Synthesize each clip of ``dataset`` (its own audio, its subject's template) and score it.

    ``model``: anything ``synthesize`` accepts; pass a loaded ``Models`` to avoid reloading per clip.
    Seeds are ``seed + clip index``, so every clip's result is reproducible on its own.
    """
    from difface_usd.engine.api import load_models, synthesize

    models = load_models(model)
    parts = tuple(p for p in ("face", "head") if getattr(models, p) is not None)
    face_model = models.face
    if regions is None and face_model is not None:
        regions = default_regions(face_model.template.shape[0])
    n = len(dataset) if limit is None else min(limit, len(dataset))
    report = Report(guidance=guidance)
    for i in range(n):
        clip = dataset[i]
        if clip.audio is None:
            continue
        fps = models.get(parts[0]).fps
        if abs(clip.fps - fps) > 1e-6:
            raise DatasetError(f"clip {clip.id}: dataset is at {clip.fps} fps, the model at {fps} fps")
        template = None
        if face_model is not None and clip.template is not None:
            if clip.template.shape != face_model.template.shape:
                raise TopologyError(f"clip {clip.id}: template has {clip.template.shape[0]} vertices, "
                                    f"the face model {face_model.path} expects {face_model.template.shape[0]}")
            template = clip.template
        if face_model is not None and regions is None and clip.vertices is not None:
            raise DatasetError(f"no lip regions for the {face_model.template.shape[0]}-vertex topology of "
                               f"{face_model.path}: pass a regions file (lips, lip_upper_mid, lip_lower_mid)")
        result = synthesize((clip.audio, clip.sample_rate), model=models, seed=seed + i, samples=samples,
                            steps=steps, sampler=sampler, guidance=guidance, template=template, parts=parts)
        scores = score_clip(clip, result.face if "face" in parts else None,
                            result.head if "head" in parts else None, result.fps, regions)
        report.clips.append({"id": clip.id, **scores})
        if progress is not None:
            progress(i + 1, n)
    return report


def guidance_sweep(model, dataset: MotionDataset, scales: Sequence[float], **options) -> list[Report]:
    """One :func:`evaluate` per guidance scale (same seeds), for the model card's fidelity/diversity curve."""
    from difface_usd.engine.api import load_models

    models = load_models(model)
    return [evaluate(models, dataset, guidance=float(s), **options) for s in scales]


def joined_speech(dataset: MotionDataset, seconds: float) -> tuple[np.ndarray, int]:
    """The dataset's clips' audio joined end to end (the split repeated when it is too short) and cut
    to ``seconds``: a long line of speech for the long-line checks."""
    parts, total, i = [], 0, 0
    sample_rate = dataset[0].sample_rate
    while total < seconds * sample_rate:
        clip = dataset[i % len(dataset)]
        if clip.sample_rate != sample_rate:
            raise DatasetError(f"clip {clip.id}: {clip.sample_rate} Hz, the first clip {sample_rate} Hz")
        parts.append(clip.audio)
        total += len(clip.audio)
        i += 1
    return np.concatenate(parts)[: int(seconds * sample_rate)], sample_rate


def long_line_head(model, dataset: MotionDataset, seconds: float, *, seed: int = 0,
                   window_s: float = 60.0, **options) -> dict:
    """Head statistics of one long line (``joined_speech``) and the mean of each ``window_s``
    window (the per-minute means a long line must hold); ``options`` go to ``synthesize``."""
    from difface_usd.engine.api import synthesize

    audio = joined_speech(dataset, seconds)
    result = synthesize(audio, model=model, seed=seed, parts=("head",), **options)
    head = result.head[0]
    means = metrics.window_means(head, result.fps, window_s)
    return {"seconds": seconds, "window_s": window_s,
            **{k: np.round(v, 2).tolist() for k, v in metrics.head_statistics(head, result.fps).items()},
            "window_means": means.round(2).tolist(), "window_mean_spread": np.ptp(means, 0).round(2).tolist()}
