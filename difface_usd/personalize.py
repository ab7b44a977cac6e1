"""``personalize``: fine-tune the models on takes of one actor read from USD. Behind
``difface personalize``.

Takes are read and checked on the stage side (``stage.take``) before anything is written; the
tail of each take is held out for validation; the fine-tune is the engine's own
(``training.train`` with ``init``, resumable in the output folder). The face learns a new style
(``new_style``: a shot selects it with ``difface:style``). The head has no styles: by default its
spread per axis is fitted to the takes (``head_gain``: the base weights, the normalisation's std
scaled), or it is fine-tuned whole on the takes' head rotation (``head_mode="full"``); how much an
actor nods and turns is style the audio does not carry (``docs/model_card.md``). A part not
personalised is copied from the base, so the folder is a complete model ``difface:model`` selects.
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
from difface_usd.errors import ModelError, OutputError, StageError

VAL_FRACTION = 0.15       # of each take, at its end
MIN_VAL_S = 1.0
SUMMARY = "personalize.json"
# How the head is personalised. "gain": its spread per axis, fitted to the takes (the base model's
# head on the takes' own audio, its within-window variance against the takes'; the base weights
# kept, the normalisation's std scaled): 3 numbers fitted. "full": the whole head model fine-tuned
# on the takes (``steps``). Measured on the corpus from a minute of takes (docs/model_card.md,
# "Head personalisation"): the gain within 25% of the actors' std on every axis for 5 of 6
# actor-and-take pairs (worst +41%), the fine-tune for 3 of 6 (worst +102%), at 3-4x the time.
HEAD_MODES = ("gain", "full")
GAIN_SAMPLES = 3                  # head samples per take the gain is fitted on
GAIN_RANGE = (0.2, 5.0)           # a fitted gain outside this is refused (a take with no head motion to speak of)


@dataclass
class PersonalizeRequest:
    takes: list[str]
    out: str
    prim: str | None = None
    name: str = "actor"
    steps: int = 300
    mode: str = "style+decoder"       # what of the face trains (the head trains whole)
    base: str | None = None           # model folder to start from (None: the shipped models)
    seed: int = 0
    eval_steps: int = 25              # DDIM steps of the face's validation synthesis
    batch_size: int = 8
    parts: tuple[str, ...] | None = None   # None: the face, and the head where every take has head motion
    head_mode: str = "gain"           # how the head is personalised (HEAD_MODES)


@dataclass
class PersonalizeSummary:
    model: str
    style: str | None                 # the face's new style; None when only the head was fine-tuned
    mode: str
    steps: int
    takes: list[dict]
    train_seconds: float
    val_seconds: float
    val_loss: dict                    # per fine-tuned part
    parts: tuple[str, ...] = ()
    validation: dict = field(default_factory=dict)    # {"generalised": {...}, "personalised": {...}}
    head_mode: str | None = None      # how the head was personalised (HEAD_MODES), None when it was not
    head_gain: list[float] | None = None   # "gain": per axis (nod, turn, tilt)

    def as_dict(self) -> dict:
        return {"model": self.model, "style": self.style, "mode": self.mode, "steps": self.steps,
                "parts": list(self.parts), "takes": self.takes, "trainSeconds": round(self.train_seconds, 3),
                "valSeconds": round(self.val_seconds, 3), "valLoss": self.val_loss, "validation": self.validation,
                "headMode": self.head_mode, "headGain": self.head_gain}


def _split(take, name: str, index: int):
    """(train clip, validation clip): the last VAL_FRACTION (at least MIN_VAL_S) is held out; the
    head track with them where the take has one."""
    from difface_usd.datasets.base import Clip

    n = take.vertices.shape[0]
    n_val = max(int(round(n * VAL_FRACTION)), int(round(MIN_VAL_S * take.fps)))
    cut = n - n_val
    rate = take.audio.sample_rate
    at = lambda frame: int(round(frame / take.fps * rate))  # noqa: E731
    clip = lambda a, b, split: Clip(id=f"{name}_{index}_{split}", subject=name, fps=take.fps,  # noqa: E731
                                    audio=take.audio.samples[at(a):at(b)].astype(np.float32), sample_rate=rate,
                                    vertices=take.vertices[a:b], template=take.rest, meta={"split": split},
                                    head=None if take.head is None else take.head[a:b])
    return clip(0, cut, "train"), clip(cut, n, "val")


def _check_out(out: Path, style: str | None) -> None:
    """A new folder, or one an earlier (possibly interrupted) personalize run wrote (of ``style``,
    when the face is fine-tuned)."""
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a folder")
    if not out.parent.is_dir():
        raise OutputError(f"{out}: folder {out.parent} does not exist")
    if out.is_dir() and any(out.iterdir()) and not _earlier_run(out):
        raise OutputError(f"{out}: is not empty and holds no personalize run to resume; choose a new --out")
    saved = out / "face.json"
    if style is not None and saved.is_file() and json.loads(saved.read_text()).get("styles", [None])[-1:] != [style]:
        raise OutputError(f"{out}: holds a personalize run of another style; choose a new --out or its --name")


def _earlier_run(out: Path) -> bool:
    """``out`` holds what a personalize run writes: a training state to resume, or a head with a
    fitted spread (``--head-mode gain``, which a rerun fits again to the same bits)."""
    from difface_usd.engine.checkpoints import PARTS

    if any((out / f"{part}.train_state.safetensors").is_file() for part in PARTS):
        return True
    try:
        return "personalisation" in json.loads((out / "head.json").read_text())
    except (OSError, ValueError, TypeError):
        return False


def _copy_part(base, part: str, out: Path) -> None:
    """The base's ``part`` model into ``out`` as it is (a part this run does not fine-tune)."""
    loaded = getattr(base, part)
    if loaded is None:
        return
    from difface_usd.engine.checkpoints import paths_for

    for src, dest in zip(paths_for(loaded.path.with_suffix("")), paths_for(out / part)):
        _copy_file(src, dest)


def _copy_file(src: Path, dest: Path) -> None:
    """``src`` to ``dest`` byte for byte, through a temporary file renamed into place."""
    with replacing(dest) as tmp:
        shutil.copyfile(src, tmp)


def _face_scores(clips, model, style, regions, req: PersonalizeRequest) -> dict:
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


HEAD_FIGURES = ("mean", "std")      # per axis, degrees: what the head's fine-tune is for


def _head_scores(clips, model, req: PersonalizeRequest) -> dict:
    """The held-out tails' head statistics at the head model's defaults, the take's beside them."""
    from difface_usd.engine.api import synthesize
    from difface_usd.evaluation import head_scores

    figures: dict[str, list[float]] = {}
    for clip in clips:
        head = synthesize((clip.audio, clip.sample_rate), model=model, seed=req.seed, parts=("head",)).head
        n = min(head.shape[1], len(clip.head))
        for key, value in head_scores(head[:, :n], clip.head[:n], clip.fps).items():
            stat = key.split("_")[1]
            if stat in HEAD_FIGURES:
                figures.setdefault(key, []).append(value)
    return {k: round(float(np.mean(v)), 4) for k, v in figures.items()}


def _parts(req: PersonalizeRequest, takes) -> tuple[str, ...]:
    """The parts to fine-tune: as asked (the head needs head motion in every take), else the face
    plus the head where every take has head motion."""
    from difface_usd.engine.checkpoints import PARTS

    if req.parts is None:
        return ("face", "head") if all(t.head is not None for t in takes) else ("face",)
    unknown = [p for p in req.parts if p not in PARTS]
    if unknown or not req.parts:
        raise ModelError(f"--part {', '.join(unknown) or '(none)'}: expected some of {', '.join(PARTS)}")
    if "head" in req.parts:
        for take in takes:
            if take.head is None:
                raise StageError(f"{take.file}:{take.prim}: no head motion to fine-tune the head on (no "
                                 "ancestor with DiffaceHeadAPI or an animated transform)")
    return tuple(p for p in PARTS if p in req.parts)


def _check_request(req: PersonalizeRequest) -> None:
    if not req.name.strip() or req.name != req.name.strip():
        raise ModelError(f"--name {req.name!r}: a style name must be non-empty, without surrounding spaces")
    if req.steps < 1:
        raise ModelError(f"--steps {req.steps}: must be at least 1")
    from difface_usd.engine.training import TUNE_MODES
    if req.mode not in TUNE_MODES:
        raise ModelError(f"--mode {req.mode!r}: expected one of {', '.join(TUNE_MODES)}")
    if req.head_mode not in HEAD_MODES:
        raise ModelError(f"--head-mode {req.head_mode!r}: expected one of {', '.join(HEAD_MODES)}")


def _window_variance(track: np.ndarray, window: int | None) -> np.ndarray:
    """[3] the sum over ``track``'s whole ``window``-frame windows (the track itself when shorter
    than two, or with no window) of each window's frames times its variance per axis, around the
    window's own mean."""
    n = len(track)
    if window is None or n < 2 * window:
        spans = [(0, n)]
    else:
        spans = [(a, a + window) for a in range(0, n - window + 1, window)]
    return sum(float(b - a) * np.var(track[a:b], axis=0, dtype=np.float64) for a, b in spans)


def head_gain(base, clips, *, seed: int) -> np.ndarray:
    """[3] per axis, how much more (or less) the actor's head moves than the base head on the
    same audio: sqrt of the takes' pooled within-window variance over the base head's (its
    defaults, GAIN_SAMPLES samples a take), windows of the head's sampling window (``defaults.window``)."""
    from difface_usd.engine.api import Models, synthesize
    from difface_usd.engine.long_lines import windowing

    head = base.head
    plan = windowing(head.config)                 # the head's sampling window; a head sampled whole: each take whole
    window = plan.window if plan else None
    generated, recorded = np.zeros(3), np.zeros(3)
    for clip in clips:
        samples = synthesize((clip.audio, clip.sample_rate), model=Models(head=head, source=base.source), seed=seed,
                             samples=GAIN_SAMPLES, parts=("head",)).head
        n = min(samples.shape[1], len(clip.head))
        generated += sum(_window_variance(sample[:n], window) for sample in samples) / len(samples)
        recorded += _window_variance(np.asarray(clip.head[:n], np.float64), window)
    with np.errstate(divide="ignore", invalid="ignore"):
        gain = np.sqrt(recorded / generated)
    if not (np.isfinite(gain).all() and (gain >= GAIN_RANGE[0]).all() and (gain <= GAIN_RANGE[1]).all()):
        raise ModelError(f"the takes' head moves {np.round(gain, 3).tolist()} times as much as the model's on their "
                         f"audio (nod, turn, tilt), outside {GAIN_RANGE[0]}-{GAIN_RANGE[1]}: too still or too "
                         "wild a head to fit its spread; use --head-mode full or other takes")
    return gain


def _write_gain_head(base, gain: np.ndarray, out: Path, clips) -> None:
    """The base head into ``out`` with its normalisation's std scaled by ``gain`` (weights copied)."""
    from difface_usd.engine.checkpoints import paths_for

    loaded = base.head
    config = json.loads(json.dumps(loaded.config))
    norm = config["normalisation"]
    norm["std"] = [float(np.float32(s * g)) for s, g in zip(norm["std"], gain)]
    config["personalisation"] = {"headMode": "gain", "gain": [round(float(g), 6) for g in gain],
                                 "base": loaded.sha256, "takes": len(clips),
                                 "seconds": round(sum(c.n_frames for c in clips) / loaded.fps, 3)}
    (weights, _), (dest, settings) = paths_for(loaded.path.with_suffix("")), paths_for(out / "head")
    _copy_file(weights, dest)
    write_text(settings, json.dumps(config, indent=2, sort_keys=True) + "\n")


def _fine_tune(part: str, base, *, train_clips, val_clips, out: Path, req: PersonalizeRequest,
               progress) -> float | None:
    """Fine-tune the base's ``part`` into ``out`` (the face with a new style, the head whole: ``head_mode``
    "full"); its val loss."""
    from difface_usd.engine.training import TrainConfig, train

    loaded = base.get(part)
    defaults = loaded.config["defaults"]
    face = part == "face"
    cfg = TrainConfig(part=part, steps=req.steps, batch_size=req.batch_size, seed=req.seed,
                      init=str(loaded.path), new_style=req.name if face else None, tune=req.mode if face else "full",
                      sampler=defaults["sampler"], sample_steps=int(defaults["steps"]),
                      guidance=float(defaults["guidance"]), val_every=max(1, req.steps // 10),
                      save_every=max(1, req.steps // 5))
    path = train(train_clips, out, cfg, val_clips=val_clips, progress=progress)
    return json.loads(path.with_suffix(".json").read_text())["training"]["val_loss"]


def personalize(req: PersonalizeRequest, progress: Callable | None = None) -> PersonalizeSummary:
    """Read and check every take, fine-tune, write the model folder and its summary.

    ``progress`` is ``train``'s callback: called with an ``engine.training.TrainStep`` per step."""
    from difface_usd.engine.api import load_models
    from difface_usd.engine.checkpoints import PARTS
    from difface_usd.evaluation import default_regions
    from difface_usd.stage.take import read_take

    _check_request(req)
    base = load_models(req.base)
    if base.face is None:
        raise ModelError(f"{req.base}: has no face model to personalise")
    if req.name in base.face.config.get("styles", []):
        raise ModelError(f"{base.face.path}: already has a style {req.name!r}; choose another --name")
    takes = [read_take(t, template=base.face.template, fps=base.face.fps, prim=req.prim) for t in req.takes]
    parts = _parts(req, takes)
    if "head" in parts and base.head is None:
        raise ModelError(f"{req.base}: has no head model to personalise")
    out = Path(req.out).absolute()
    _check_out(out, req.name if "face" in parts else None)

    pairs = [_split(take, req.name, i) for i, take in enumerate(takes)]
    train_clips, val_clips = [p[0] for p in pairs], [p[1] for p in pairs]
    out.mkdir(parents=True, exist_ok=True)
    val_loss, gain = {}, None
    for part in parts:
        if part == "head" and req.head_mode == "gain":
            gain = head_gain(base, train_clips, seed=req.seed)
            _write_gain_head(base, gain, out, train_clips)
            val_loss[part] = None
        else:
            val_loss[part] = _fine_tune(part, base, train_clips=train_clips, val_clips=val_clips, out=out, req=req,
                                        progress=progress)
    for part in PARTS:
        if part not in parts:
            _copy_part(base, part, out)

    tuned = load_models(out)
    validation = {"generalised": {}, "personalised": {}}
    if "face" in parts:
        regions = default_regions(base.face.template.shape[0])
        validation["generalised"].update(_face_scores(val_clips, base, None, regions, req))
        validation["personalised"].update(_face_scores(val_clips, tuned, req.name, regions, req))
    if "head" in parts:
        validation["generalised"].update(_head_scores(val_clips, base, req))
        validation["personalised"].update(_head_scores(val_clips, tuned, req))
    summary = PersonalizeSummary(
        model=str(out), style=req.name if "face" in parts else None, mode=req.mode, steps=req.steps,
        takes=[{"file": t.file, "prim": t.prim, "seconds": round(t.seconds, 3), "head": t.head_prim} for t in takes],
        train_seconds=sum(c.n_frames for c in train_clips) / base.face.fps,
        val_seconds=sum(c.n_frames for c in val_clips) / base.face.fps,
        val_loss=val_loss, parts=parts, validation=validation, head_mode=req.head_mode if "head" in parts else None,
        head_gain=None if gain is None else [round(float(g), 4) for g in gain])
    write_text(out / SUMMARY, json.dumps(summary.as_dict(), indent=2, sort_keys=True) + "\n")
    return summary


def model_folder_hint(summary: PersonalizeSummary) -> str:
    model = f"asset difface:model = @{os.path.relpath(summary.model)}@"
    if summary.style is None:
        return f"select it on a face mesh with  {model}"
    return f'select it on a face mesh with  {model}  and  difface:style = "{summary.style}"'

