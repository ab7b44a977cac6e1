"""``synthesize()``: the one entry point the rest of the product calls (see docs/architecture.md)."""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from difface_usd import __version__
from difface_usd.errors import DifaceError, EditError, ModelError, TopologyError

from .checkpoints import load_model, paths_for, sha256_file
from .diffusion import SCHEDULERS, NoiseSchedule, make_scheduler
from .models import Denoiser
from .long_lines import sample_line

DEFAULT_MODEL_DIR = Path(__file__).resolve().parent.parent / "data" / "models"
PARTS = ("face", "head")
# How far (seconds) an edit's correction reaches around each known frame (sampling.EditBlend):
# lips move phone by phone, so a face keyframe reaches about one syllable; the head moves slowly.
EDIT_BLEND_S = {"face": 0.2, "head": 0.5}


@dataclass
class Edits:
    face_values: np.ndarray | None = None   # [F, V, 3] absolute positions (metres) of known frames
    face_mask: np.ndarray | None = None     # [F] bool, True = known (kept / keyframe)
    head_values: np.ndarray | None = None   # [F, 3] axis-angle radians
    head_mask: np.ndarray | None = None     # [F] bool
    face_blend_s: float | None = None       # reach of a face correction around its known frame
    head_blend_s: float | None = None       # (seconds; None = EDIT_BLEND_S, 0 = paste only)


@dataclass
class Synthesis:
    face: np.ndarray     # float32 [samples, F, V, 3], template + displacement, metres
    head: np.ndarray     # float32 [samples, F, 3], axis-angle, radians
    fps: float
    provenance: dict = field(default_factory=dict)


@dataclass
class LoadedModel:
    """A denoiser with its checkpoint config, file hash and the mapping to/from its normalised space."""

    part: str
    model: Denoiser
    config: dict
    path: Path
    sha256: str
    template: np.ndarray | None = None      # face: [V, 3]
    bounds: dict | None = None              # training-data box for x0 (sampling module docstring)

    @classmethod
    def load(cls, path: str | os.PathLike) -> "LoadedModel":
        model, config, extra = load_model(path)
        st_path = paths_for(path)[0]
        template = extra["template"].numpy() if "template" in extra else None
        bounds = {k: v for k, v in extra.items() if k.startswith("bounds.")} or None
        return cls(config["part"], model, config, st_path, sha256_file(st_path), template, bounds)

    @property
    def fps(self) -> float:
        return float(self.config["fps"])

    @property
    def encoder_spec(self) -> tuple[str, dict]:
        enc = self.config["audio_encoder"]
        return enc["name"], enc.get("config", {})

    @property
    def out_features(self) -> int:
        return self.model.decoder.out_features

    def to_model_space(self, values: np.ndarray, template: np.ndarray | None) -> torch.Tensor:
        norm = self.config["normalisation"]
        if self.part == "face":
            x = (values.astype(np.float32) - template) / np.float32(norm["scale"])
            return torch.from_numpy(np.ascontiguousarray(x.reshape(x.shape[0], -1)))
        x = (values.astype(np.float32) - np.float32(norm["mean"])) / np.float32(norm["std"])
        return torch.from_numpy(np.ascontiguousarray(x))

    def from_model_space(self, x: torch.Tensor, template: np.ndarray | None) -> np.ndarray:
        norm = self.config["normalisation"]
        a = x.numpy()
        if self.part == "face":
            a = a.reshape(a.shape[0], a.shape[1], -1, 3)
            a *= np.float32(norm["scale"])
            a += template
            return a
        return (a * np.asarray(norm["std"], np.float32) + np.asarray(norm["mean"], np.float32)).astype(np.float32)


@dataclass
class Models:
    face: LoadedModel | None = None
    head: LoadedModel | None = None
    source: str = ""

    def get(self, part: str) -> LoadedModel:
        m = getattr(self, part)
        if m is None:
            where = Path(self.source or DEFAULT_MODEL_DIR)
            if where.is_dir():
                raise ModelError(f"no {part} model: {paths_for(where / part)[0]} not found")
            raise ModelError(f"no {part} model in {where} (pass parts=... or a folder with both models)")
        return m


def load_models(source: str | os.PathLike | Models | None = None) -> Models:
    """``None``: the shipped models; a folder with ``face.*``/``head.*``; or one ``.safetensors``."""
    if isinstance(source, Models):
        return source
    path = Path(source) if source is not None else DEFAULT_MODEL_DIR
    if source is None or path.is_dir():
        found = {p: LoadedModel.load(path / p) for p in PARTS if paths_for(path / p)[0].is_file()}
        if not found:
            raise ModelError(f"no model in {path} (expected {paths_for(path / 'face')[0].name} "
                             f"and/or {paths_for(path / 'head')[0].name})")
        return Models(source=str(path), **found)
    if not paths_for(path)[0].is_file():
        raise ModelError(f"model not found: {paths_for(path)[0]}")
    loaded = LoadedModel.load(path)
    return Models(source=str(path), **{loaded.part: loaded})


def _part_seed(seed: int, part: str) -> int:
    return int(np.random.SeedSequence([int(seed), PARTS.index(part)]).generate_state(1, dtype=np.uint64)[0] >> 1)


def _read_audio(audio) -> tuple[np.ndarray, int, str]:
    from difface_usd.audio_io import audio_sha256, check_audio, load_audio

    if isinstance(audio, (str, os.PathLike)):
        samples, sr = load_audio(audio)
    else:
        try:
            raw, sr = audio
        except (TypeError, ValueError):
            raise DifaceError("audio must be a path, a (samples, sample_rate) tuple or None") from None
        samples = check_audio(raw, sr)
    return samples, int(sr), audio_sha256(samples, sr)


def _check_mask(values, mask, n_frames: int, shape_tail: tuple, name: str):
    if values is None and mask is None:
        return None, None
    if values is None or mask is None:
        raise EditError(f"edits.{name}_values and edits.{name}_mask must be given together")
    mask = np.asarray(mask, dtype=bool)
    values = np.asarray(values)
    if mask.shape != (n_frames,):
        raise EditError(f"edits.{name}_mask has shape {mask.shape}, the shot has {n_frames} model frames")
    if values.shape != (n_frames, *shape_tail):
        raise EditError(f"edits.{name}_values has shape {values.shape}, expected {(n_frames, *shape_tail)}")
    if not np.all(np.isfinite(values[mask])):
        raise EditError(f"edits.{name}_values has non-finite values on known frames")
    return values, mask


def _blend_seconds(value, part: str) -> float:
    if value is None:
        return EDIT_BLEND_S[part]
    if not (np.isfinite(value) and value >= 0):
        raise EditError(f"edits.{part}_blend_s must be a non-negative number of seconds, got {value!r}")
    return float(value)


def synthesize(audio, *, model=None, seed: int = 0, samples: int = 1, steps: int | None = None,
               sampler: str | None = None, guidance: float | None = None, edits: Edits | None = None,
               frames: int | None = None, template: np.ndarray | None = None,
               parts=("face", "head"), progress: Callable[[int, int], None] | None = None,
               style: str | None = None) -> Synthesis:
    """Generate ``samples`` face and head animations for ``audio`` (see docs/engine.md).

    ``style``: a style name the face model was trained or fine-tuned with (``None`` = none).
    """
    models = load_models(model)
    parts = tuple(parts)
    if not parts or any(p not in PARTS for p in parts):
        raise DifaceError(f"parts must be a non-empty subset of {PARTS}, got {parts}")
    if samples < 1:
        raise DifaceError(f"samples must be at least 1, got {samples}")
    loaded = {p: models.get(p) for p in parts}
    fps_set = {m.fps for m in loaded.values()}
    if len(fps_set) != 1:
        raise ModelError(f"face and head models disagree on fps: {sorted(fps_set)} ({models.source})")
    fps = fps_set.pop()

    if audio is None:
        if frames is None or frames < 1:
            raise EditError("unconditional synthesis (audio=None) needs frames >= 1")
        n_frames, wav, sr, audio_hash = int(frames), None, None, None
    else:
        from difface_usd.audio_io import n_model_frames

        wav, sr, audio_hash = _read_audio(audio)
        n_frames = n_model_frames(len(wav), sr, fps)
        if frames is not None and frames != n_frames:
            raise EditError(f"frames={frames} disagrees with the audio's {n_frames} frames at {fps} fps")
    edits = edits or Edits()
    # every request is checked before any sampling starts
    jobs = [_Job.plan(lm, n_frames, sampler, steps, 0.0 if wav is None else guidance, template, edits,
                      style, samples) for lm in loaded.values()]

    total, done = sum(j.steps for j in jobs), 0
    features: dict[str, torch.Tensor] = {}
    results: dict[str, np.ndarray] = {}
    for job in jobs:
        feats = None
        if wav is not None:
            from .audio import encode_clip, get_encoder

            name, cfg = job.lm.encoder_spec
            key = repr((name, sorted(cfg.items())))
            if key not in features:   # face and head share one encoding when they use one encoder
                features[key] = encode_clip(get_encoder(name, **cfg), wav, sr, n_frames)
            feats = features[key][None]
        results[job.lm.part] = job.run(feats, n_frames, samples, _part_seed(seed, job.lm.part),
                                       None if progress is None else (lambda i, n, d=done: progress(d + i, total)))
        done += job.steps

    face = results.get("face", np.zeros((samples, n_frames, 0, 3), np.float32))   # V = 0: not requested
    head = results.get("head", np.zeros((samples, n_frames, 3), np.float32))
    provenance = {"tool": "difface-usd", "tool_version": __version__, "seed": int(seed), "samples": samples,
                  "audio_sha256": audio_hash, "frames": n_frames, "fps": fps,
                  "parts": {j.lm.part: j.provenance(_part_seed(seed, j.lm.part)) for j in jobs},
                  "edits": {f"{j.lm.part}_known_frames": int(j.mask.sum()) if j.mask is not None else 0
                            for j in jobs}}
    return Synthesis(face=face, head=head, fps=fps, provenance=provenance)


@dataclass
class _Job:
    """One part's validated request: sampler settings, template, known values and mask."""

    lm: LoadedModel
    sampler: str
    steps: int
    guidance: float
    template: np.ndarray | None
    values: np.ndarray | None
    mask: np.ndarray | None
    style: torch.Tensor | None
    style_name: str | None
    blend_s: float = 0.0

    @classmethod
    def plan(cls, lm, n_frames, sampler, steps, guidance, template, edits, style, samples) -> "_Job":
        defaults = lm.config["defaults"]
        sampler = sampler or defaults["sampler"]
        steps = int(steps or defaults["steps"])
        guidance = float(defaults["guidance"] if guidance is None else guidance)
        if sampler not in SCHEDULERS:
            raise ModelError(f"unknown sampler {sampler!r} for {lm.path}; choose one of {sorted(SCHEDULERS)}")
        if not 1 <= steps <= lm.config["diffusion"]["n_steps"]:
            raise ModelError(f"steps={steps} outside 1..{lm.config['diffusion']['n_steps']} for {lm.path}")
        if lm.part == "face":
            tmpl = lm.template if template is None else np.asarray(template, dtype=np.float32)
            if tmpl.shape != lm.template.shape:
                raise TopologyError(f"template has {tmpl.shape[0]} points, the face model {lm.path} "
                                    f"expects {lm.template.shape[0]}")
            values, mask = _check_mask(edits.face_values, edits.face_mask, n_frames, tmpl.shape, "face")
            return cls(lm, sampler, steps, guidance, tmpl, values, mask, _style_tensor(lm, style, samples), style,
                       _blend_seconds(edits.face_blend_s, "face"))
        values, mask = _check_mask(edits.head_values, edits.head_mask, n_frames, (3,), "head")
        return cls(lm, sampler, steps, guidance, None, values, mask, None, None, _blend_seconds(edits.head_blend_s, "head"))

    def run(self, feats, n_frames: int, samples: int, seed: int, progress) -> np.ndarray:
        lm = self.lm
        edited = self.mask is not None and self.mask.any()
        known = lm.to_model_space(self.values, self.template) if edited else None
        with torch.inference_mode():
            cond = lm.model.condition(feats, n_frames)
        scheduler = make_scheduler(self.sampler, NoiseSchedule(lm.config["diffusion"]["n_steps"]))
        x = sample_line(lm.model, cond, scheduler, steps=self.steps, samples=samples, out_features=lm.out_features,
                        guidance=self.guidance, generator=torch.Generator().manual_seed(seed), known=known,
                        mask=torch.from_numpy(self.mask) if edited else None, style=self.style,
                        blend_frames=self.blend_s * lm.fps, bounds=lm.bounds, progress=progress,
                        features=feats, config=lm.config)   # windows for long lines: long_lines.py
        out = lm.from_model_space(x, self.template)
        if edited:
            # x0 is pasted exactly in model space; paste the user's values too, so the round trip
            # through normalisation cannot move a keyframe by a float ulp.
            out[:, self.mask] = self.values[self.mask].astype(np.float32)
        return out

    def provenance(self, seed: int) -> dict:
        return {"model": str(self.lm.path), "model_sha256": self.lm.sha256, "sampler": self.sampler,
                "steps": self.steps, "guidance": self.guidance, "seed": seed,
                "audio_encoder": self.lm.encoder_spec[0], "style": self.style_name,
                "edit_blend_s": self.blend_s}


def _style_tensor(lm: LoadedModel, style: str | None, samples: int) -> torch.Tensor | None:
    if style is None:
        return None
    styles = lm.config.get("styles", [])
    if style not in styles:
        raise ModelError(f"style {style!r} not in {lm.path} (has: {', '.join(styles) or 'none'})")
    return torch.full((samples,), styles.index(style), dtype=torch.long)
