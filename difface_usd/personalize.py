"""``personalize``: fine-tune the face model on takes of one actor read from USD. Behind
``difface personalize``.

Takes are read and checked on the stage side (``stage.take``) before anything is written; the
tail of each take is held out for validation; the fine-tune is the engine's own
(``training.train`` with ``init`` + ``new_style``, resumable in the output folder); the folder
gets the new face model and the base head model, so a shot selects it with ``difface:model``
(the folder) and ``difface:style`` (the name).
"""
from __future__ import annotations

import json
import os
import shutil
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from difface_usd.atomic import replacing, write_text
from difface_usd.errors import ModelError, OutputError

VAL_FRACTION = 0.15       # of each take, at its end
MIN_VAL_S = 1.0
SUMMARY = "personalize.json"


@dataclass
class PersonalizeRequest:
    takes: list[str]
    out: str
    prim: str | None = None
    name: str = "actor"
    steps: int = 300
    mode: str = "style+decoder"
    base: str | None = None           # model folder to start from (None: the shipped models)
    seed: int = 0
    eval_steps: int = 25              # DDIM steps of the validation synthesis
    batch_size: int = 8


@dataclass
class PersonalizeSummary:
    model: str
    style: str
    mode: str
    steps: int
    takes: list[dict]
    train_seconds: float
    val_seconds: float
    val_loss: float | None
    validation: dict = field(default_factory=dict)    # {"generalised": {...}, "personalised": {...}}

    def as_dict(self) -> dict:
        return {"model": self.model, "style": self.style, "mode": self.mode, "steps": self.steps,
                "takes": self.takes, "trainSeconds": round(self.train_seconds, 3),
                "valSeconds": round(self.val_seconds, 3), "valLoss": self.val_loss, "validation": self.validation}


def _split(take, name: str, index: int):
    """(train clip, validation clip): the last VAL_FRACTION (at least MIN_VAL_S) is held out."""
    from difface_usd.datasets.base import Clip

    n = take.vertices.shape[0]
    n_val = max(int(round(n * VAL_FRACTION)), int(round(MIN_VAL_S * take.fps)))
    cut = n - n_val
    rate = take.audio.sample_rate
    at = lambda frame: int(round(frame / take.fps * rate))  # noqa: E731
    clip = lambda a, b, split: Clip(id=f"{name}_{index}_{split}", subject=name, fps=take.fps,  # noqa: E731
                                    audio=take.audio.samples[at(a):at(b)].astype(np.float32), sample_rate=rate,
                                    vertices=take.vertices[a:b], template=take.rest, meta={"split": split})
    return clip(0, cut, "train"), clip(cut, n, "val")


def _check_out(out: Path, style: str) -> None:
    """A new folder, or one an earlier (possibly interrupted) personalize run of ``style`` wrote."""
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not (out / "face.train_state.safetensors").is_file():
        raise OutputError(f"{out}: is not empty and holds no personalize run to resume; choose a new --out")
    saved = out / "face.json"
    if saved.is_file() and json.loads(saved.read_text()).get("styles", [None])[-1:] != [style]:
        raise OutputError(f"{out}: holds a personalize run of another style; choose a new --out or its --name")


def _copy_head(base, out: Path) -> None:
    if base.head is None:
        return
    from difface_usd.engine.checkpoints import paths_for

    for src, dest in zip(paths_for(base.head.path.with_suffix("")), paths_for(out / "head")):
        with replacing(dest) as tmp:
            shutil.copyfile(src, tmp)


def _scores(clips, model, style, regions, req: PersonalizeRequest) -> dict:
    from difface_usd import metrics
    from difface_usd.engine.api import synthesize

    figures: dict[str, list[float]] = {}
    for clip in clips:
        face = synthesize((clip.audio, clip.sample_rate), model=model, seed=req.seed, parts=("face",),
                          sampler="ddim", steps=req.eval_steps, template=clip.template, style=style).face[0]
        n = min(len(face), len(clip.vertices))
        gt, pred = clip.vertices[:n], face[:n]
        figures.setdefault("vertexErrorMm", []).append(float(np.linalg.norm(gt - pred, axis=-1).mean() * 1000))
        if regions is not None:       # lip regions are known for the default head's topology
            figures.setdefault("lipSyncMm", []).append(metrics.lip_sync_dtw(gt, pred, regions.upper, regions.lower))
            figures.setdefault("lveMm", []).append(metrics.lip_vertex_error(gt, pred, regions.lips))
    return {k: round(float(np.mean(v)), 4) for k, v in figures.items()}


def personalize(req: PersonalizeRequest, progress: Callable | None = None) -> PersonalizeSummary:
    """Read and check every take, fine-tune, write the model folder and its summary.

    ``progress`` is ``train``'s callback: called with an ``engine.training.TrainStep`` per step."""
    from difface_usd.engine.api import load_models
    from difface_usd.engine.training import TUNE_MODES, TrainConfig, train
    from difface_usd.evaluation import default_regions
    from difface_usd.stage.take import read_take

    if not req.name.strip() or req.name != req.name.strip():
        raise ModelError(f"--name {req.name!r}: a style name must be non-empty, without surrounding spaces")
    if req.steps < 1:
        raise ModelError(f"--steps {req.steps}: must be at least 1")
    if req.mode not in TUNE_MODES:
        raise ModelError(f"--mode {req.mode!r}: expected one of {', '.join(TUNE_MODES)}")
    base = load_models(req.base)
    if base.face is None:
        raise ModelError(f"{req.base}: has no face model to personalise")
    if req.name in base.face.config.get("styles", []):
        raise ModelError(f"{base.face.path}: already has a style {req.name!r}; choose another --name")
    takes = [read_take(t, template=base.face.template, fps=base.face.fps, prim=req.prim) for t in req.takes]
    out = Path(req.out).absolute()
    _check_out(out, req.name)

    pairs = [_split(take, req.name, i) for i, take in enumerate(takes)]
    train_clips, val_clips = [p[0] for p in pairs], [p[1] for p in pairs]
    defaults = base.face.config["defaults"]
    cfg = TrainConfig(part="face", steps=req.steps, batch_size=req.batch_size, seed=req.seed,
                      init=str(base.face.path), new_style=req.name, tune=req.mode,
                      sampler=defaults["sampler"], sample_steps=int(defaults["steps"]),
                      guidance=float(defaults["guidance"]), val_every=max(1, req.steps // 10),
                      save_every=max(1, req.steps // 5))
    out.mkdir(parents=True, exist_ok=True)
    face_path = train(train_clips, out, cfg, val_clips=val_clips, progress=progress)
    _copy_head(base, out)

    tuned = load_models(out)
    regions = default_regions(base.face.template.shape[0])
    validation = {"generalised": _scores(val_clips, base, None, regions, req),
                  "personalised": _scores(val_clips, tuned, req.name, regions, req)}
    summary = PersonalizeSummary(
        model=str(out), style=req.name, mode=req.mode, steps=req.steps,
        takes=[{"file": t.file, "prim": t.prim, "seconds": round(t.seconds, 3)} for t in takes],
        train_seconds=sum(c.n_frames for c in train_clips) / base.face.fps,
        val_seconds=sum(c.n_frames for c in val_clips) / base.face.fps,
        val_loss=json.loads(face_path.with_suffix(".json").read_text())["training"]["val_loss"],
        validation=validation)
    write_text(out / SUMMARY, json.dumps(summary.as_dict(), indent=2, sort_keys=True) + "\n")
    return summary


def model_folder_hint(summary: PersonalizeSummary) -> str:
    return (f"select it on a face mesh with  asset difface:model = @{os.path.relpath(summary.model)}@  and  "
            f'difface:style = "{summary.style}"')
