"""``synthesize()``: the one entry point the rest of the product calls (see docs/architecture.md)."""
from __future__ import annotations

import functools
import os
import threading
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from difface_usd import __version__
from difface_usd.assets.healing import healed_blinks, healed_blinks_digest, known_gate
from difface_usd.errors import DiffaceError, EditError, ModelError, TopologyError

from .checkpoints import check_sampling_config, load_model, paths_for, sha256_file
from .diffusion import SCHEDULERS, NoiseSchedule, make_scheduler
from .models import Denoiser
from .long_lines import sample_in_windows, windows_for
from .sampling import Clip, SamplingPlan, sample_many
from .threads import run_loops

DEFAULT_MODEL_DIR = Path(__file__).resolve().parent.parent / "data" / "models"
PARTS = ("face", "head")
# How far (seconds) an edit's correction reaches around each known frame (sampling.EditBlend):
# lips move phone by phone, so a face keyframe reaches about one syllable; the head moves slowly.
EDIT_BLEND_S = {"face": 0.2, "head": 0.5}
# Gaps between known frames up to this long (seconds) are bridged: corrections hand over across
# the whole gap, so a face keyframe inside a short edit range does not fade out in a step. The
# head model sees its known frames (GMD) and keeps its measured blend.
EDIT_BRIDGE_S = {"face": 1.0, "head": 0.0}
EDIT_BLEND_EVERY_STEP = {"face": False, "head": True}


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
        check_sampling_config(path, config)
        st_path = paths_for(path)[0]
        template = extra["template"].numpy() if "template" in extra else None
        bounds = {k: v for k, v in extra.items() if k.startswith("bounds.")} or None
        return cls(config["part"], model, config, st_path, sha256_file(st_path), template=template, bounds=bounds)

    @property
    def fps(self) -> float:
        return float(self.config["fps"])

    @property
    def sampling_config(self) -> dict:
        """What of the checkpoint's JSON decides its results besides the weights: the audio
        encoder's settings, the sampling defaults, the normalisation (a head personalised by its
        spread changes only that) and the diffusion schedule (part of every request hash)."""
        return {key: self.config.get(key) for key in ("audio_encoder", "defaults", "normalisation", "diffusion")}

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


_LOADED: dict[tuple, Models] = {}   # batch workers load each model once (keyed by the files' stats)


def load_models(source: str | os.PathLike | Models | None = None) -> Models:
    """``None``: the shipped models; a folder with ``face.*``/``head.*``; or one ``.safetensors``.

    Loaded once per process: a later call with unchanged files returns the same ``Models``.
    """
    if isinstance(source, Models):
        return source
    path = Path(source) if source is not None else DEFAULT_MODEL_DIR
    key = (str(path.resolve()), *_file_stats(path))
    if key not in _LOADED:
        if len(_LOADED) >= 4:  # a few model sets per worker; do not hoard
            _LOADED.pop(next(iter(_LOADED)))
        _LOADED[key] = _load_models(source)
    return _LOADED[key]


def _file_stats(path: Path) -> tuple:
    files = [f for p in PARTS for f in paths_for(path / p)] if path.is_dir() else list(paths_for(path))
    return tuple((f.name, f.stat().st_mtime_ns, f.stat().st_size) for f in files if f.is_file())


def _load_models(source) -> Models:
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
            raise DiffaceError("audio must be a path, a (samples, sample_rate) tuple or None") from None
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


@dataclass
class Line:
    """One synthesis request: a line of audio (or ``None`` with ``frames``) and its settings.

    ``style``: a style name the face model was trained or fine-tuned with (``None`` = none).
    ``template``: the face mesh's rest points in the model's vertex order (default: the model's).
    """

    audio: object = None
    seed: int = 0
    samples: int = 1
    steps: int | None = None
    sampler: str | None = None
    guidance: float | None = None
    edits: Edits | None = None
    frames: int | None = None
    template: np.ndarray | None = None
    parts: tuple = PARTS
    style: str | None = None


def synthesize(audio, *, model=None, progress: Callable[[int, int], None] | None = None, **settings) -> Synthesis:
    """Generate ``samples`` face and head animations for ``audio`` (see docs/engine.md).

    ``settings`` are the fields of ``Line`` (seed, samples, steps, sampler, guidance, edits,
    frames, template, parts, style). ``progress(done, total)`` counts denoising steps.
    """
    return synthesize_many([Line(audio, **settings)], model=model, progress=progress)[0]


def synthesize_many(lines: list[Line], *, model=None,
                    progress: Callable[[int, int], None] | None = None) -> list[Synthesis]:
    """``synthesize`` for many lines in as few denoising loops as their settings allow.

    Lines whose part shares a sampler, step count, guidance and sample count are denoised in one
    batched loop; each result is bit-identical to synthesizing that line alone. Every line is
    checked before the first step, so one bad line fails the call before any work is done.
    """
    models = load_models(model)
    plans = [_LinePlan.make(line, models) for line in lines]
    jobs = [(p, job) for p in plans for job in p.jobs]
    # every clip is encoded first, at the caller's thread count (large products); the loops then
    # run at the sampling count (threads.py). Face and head share one encoding where they can.
    features: dict[tuple, torch.Tensor] = {}
    for plan, job in jobs:
        plan.features(job.lm, features)
    _denoise(jobs, features, progress)
    return [p.synthesis() for p in plans]


def _denoise(jobs: list, features: dict, progress: Callable[[int, int], None] | None) -> None:
    """Every job's denoising loops: long lines alone in windows, the rest batched. Loops do not
    depend on each other (a line's face and head, a batch's buckets), so they run side by side
    where the caller's threads allow (``threads.run_loops``), the costliest first."""
    windowed = [(p, job, w) for p, job in jobs if (w := windows_for(job.lm.config, p.n_frames))]   # long lines
    alone = {id(job) for _, job, _ in windowed}
    groups: dict[tuple, list] = {}
    for plan, job in jobs:
        if id(job) not in alone:
            groups.setdefault(job.batch_key(plan.line.samples), []).append((plan, job))
    loops = [_Loop.windowed(plan, job, windows, features) for plan, job, windows in windowed]
    loops += [_Loop.batched(bucket, features) for members in groups.values() for bucket in _buckets(members)]
    loops.sort(key=lambda loop: -loop.cost)
    counter = _StepCounter(progress, [loop.steps for loop in loops])
    run_loops([functools.partial(loop.run, counter.reporter(k)) for k, loop in enumerate(loops)])


@dataclass(frozen=True)
class _Loop:
    """One denoising loop of ``_denoise``: ``run(report)`` samples its members and stores their results."""

    steps: int
    cost: float            # steps x frames of the rows it samples: which loop to start first
    run: Callable[[Callable[[int, int], None] | None], None]

    @classmethod
    def windowed(cls, plan, job, windows, features: dict) -> "_Loop":
        def run(report):
            feats = plan.features(job.lm, features)
            clip = job.clip(feats, plan.n_frames, plan.line.samples, _part_seed(plan.line.seed, job.lm.part))
            x = sample_in_windows(job.lm.model, feats, windows, clip=clip,
                                  plan=job.sampling_plan(plan.line.samples), progress=report)
            plan.results[job.lm.part] = job.finish(x)
        return cls(job.steps, job.steps * plan.line.samples * plan.n_frames, run)

    @classmethod
    def batched(cls, members: list, features: dict) -> "_Loop":
        lead_plan, lead = members[0]

        def run(report):
            clips = [job.clip(plan.features(job.lm, features), plan.n_frames, plan.line.samples,
                              _part_seed(plan.line.seed, job.lm.part)) for plan, job in members]
            xs = sample_many(lead.lm.model, clips, lead.sampling_plan(lead_plan.line.samples), progress=report)
            for (plan, job), x in zip(members, xs):
                plan.results[job.lm.part] = job.finish(x)
        rows = sum(plan.line.samples for plan, _ in members)
        return cls(lead.steps, lead.steps * rows * max(plan.n_frames for plan, _ in members), run)


class _StepCounter:
    """``progress(done, total)`` over loops that may run side by side: each loop reports its own
    steps, the sum goes out under a lock (one call at a time, never backwards)."""

    def __init__(self, progress: Callable[[int, int], None] | None, steps: list[int]):
        self.progress, self.done, self.total = progress, [0] * len(steps), sum(steps)
        self.lock = threading.Lock()

    def reporter(self, k: int) -> Callable[[int, int], None] | None:
        if self.progress is None:
            return None

        def report(i: int, n: int) -> None:
            with self.lock:
                self.done[k] = i
                self.progress(sum(self.done), self.total)
        return report


# A loop's fixed cost per step, in frames of one sampled row: what one more loop costs next to
# holding a shorter clip at a longer clip's length (every row of a loop runs at its longest length).
LOOP_COST_FRAMES = 48


def _buckets(members: list) -> list[list]:
    """Split one group of ``(plan, job)`` into loops of similar lengths, minimising
    ``sum(LOOP_COST_FRAMES + rows * longest)`` over the loops (exact, over the length order)."""
    members = sorted(members, key=lambda m: m[0].n_frames)
    n = len(members)
    best, cut = [0.0] + [float("inf")] * n, [0] * (n + 1)
    for i in range(1, n + 1):
        longest = members[i - 1][0].n_frames
        for j in range(i):
            cost = best[j] + LOOP_COST_FRAMES + (i - j) * longest
            if cost < best[i]:
                best[i], cut[i] = cost, j
    loops, i = [], n
    while i > 0:
        loops.append(members[cut[i]:i])
        i = cut[i]
    return loops[::-1]


@dataclass
class _LinePlan:
    """One line's validated request: its audio, frame count and one job per part."""

    line: Line
    fps: float
    n_frames: int
    wav: np.ndarray | None
    sr: int | None
    audio_hash: str | None
    jobs: list
    results: dict = field(default_factory=dict)

    @classmethod
    def make(cls, line: Line, models: Models) -> "_LinePlan":
        parts = tuple(line.parts)
        if not parts or any(p not in PARTS for p in parts):
            raise DiffaceError(f"parts must be a non-empty subset of {PARTS}, got {parts}")
        if line.samples < 1:
            raise DiffaceError(f"samples must be at least 1, got {line.samples}")
        loaded = [models.get(p) for p in parts]
        fps_set = {m.fps for m in loaded}
        if len(fps_set) != 1:
            raise ModelError(f"face and head models disagree on fps: {sorted(fps_set)} ({models.source})")
        fps = fps_set.pop()
        if line.audio is None:
            if line.frames is None or line.frames < 1:
                raise EditError("unconditional synthesis (audio=None) needs frames >= 1")
            n_frames, wav, sr, audio_hash = int(line.frames), None, None, None
        else:
            from difface_usd.audio_io import n_model_frames

            wav, sr, audio_hash = _read_audio(line.audio)
            n_frames = n_model_frames(len(wav), sr, fps)
            if line.frames is not None and line.frames != n_frames:
                raise EditError(f"frames={line.frames} disagrees with the audio's {n_frames} frames at {fps} fps")
        jobs = [_Job.plan(lm, line=line, n_frames=n_frames, unconditional=wav is None) for lm in loaded]
        return cls(line, fps, n_frames, wav=wav, sr=sr, audio_hash=audio_hash, jobs=jobs)

    def features(self, lm: LoadedModel, cache: dict) -> torch.Tensor | None:
        """The line's encoded audio for ``lm``'s encoder (face and head share one encoding)."""
        if self.wav is None:
            return None
        from .audio import clip_config, encode_clip, get_encoder

        name, cfg = lm.encoder_spec
        encoder = get_encoder(name, **cfg)
        key = (self.audio_hash, self.n_frames, name,
               repr(sorted(clip_config(encoder, len(self.wav), self.sr).items())))
        if key not in cache:
            cache[key] = encode_clip(encoder, self.wav, self.sr, self.n_frames)
        return cache[key][None]

    def synthesis(self) -> Synthesis:
        line, n = self.line, self.n_frames
        face = self.results.get("face", np.zeros((line.samples, n, 0, 3), np.float32))   # V = 0: not requested
        head = self.results.get("head", np.zeros((line.samples, n, 3), np.float32))
        provenance = {"tool": "difface-usd", "tool_version": __version__, "seed": int(line.seed),
                      "samples": line.samples, "audio_sha256": self.audio_hash, "frames": n, "fps": self.fps,
                      "parts": {j.lm.part: j.provenance(_part_seed(line.seed, j.lm.part)) for j in self.jobs},
                      "edits": {f"{j.lm.part}_known_frames": int(j.mask.sum()) if j.mask is not None else 0
                                for j in self.jobs}}
        return Synthesis(face=face, head=head, fps=self.fps, provenance=provenance)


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
    style: str | None
    blend_s: float = 0.0

    @classmethod
    def plan(cls, lm: LoadedModel, *, line: Line, n_frames: int, unconditional: bool) -> "_Job":
        defaults = lm.config["defaults"]
        sampler = line.sampler or defaults["sampler"]
        steps = int(line.steps or defaults["steps"])
        guidance = 0.0 if unconditional else float(defaults["guidance"] if line.guidance is None else line.guidance)
        if sampler not in SCHEDULERS:
            raise ModelError(f"unknown sampler {sampler!r} for {lm.path}; choose one of {sorted(SCHEDULERS)}")
        if not 1 <= steps <= lm.config["diffusion"]["n_steps"]:
            raise ModelError(f"steps={steps} outside 1..{lm.config['diffusion']['n_steps']} for {lm.path}")
        edits = line.edits or Edits()
        common = dict(lm=lm, sampler=sampler, steps=steps, guidance=guidance)
        if lm.part == "face":
            tmpl = lm.template if line.template is None else np.asarray(line.template, dtype=np.float32)
            if tmpl.shape != lm.template.shape:
                raise TopologyError(f"template has {tmpl.shape[0]} points, the face model {lm.path} "
                                    f"expects {lm.template.shape[0]}")
            values, mask = _check_mask(edits.face_values, edits.face_mask, n_frames, tmpl.shape, "face")
            _style_index(lm, line.style)
            return cls(**common, template=tmpl, values=values, mask=mask, style=line.style,
                       blend_s=_blend_seconds(edits.face_blend_s, "face"))
        values, mask = _check_mask(edits.head_values, edits.head_mask, n_frames, (3,), "head")
        return cls(**common, template=None, values=values, mask=mask, style=None,
                   blend_s=_blend_seconds(edits.head_blend_s, "head"))

    @property
    def edited(self) -> bool:
        return self.mask is not None and bool(self.mask.any())

    def batch_key(self, samples: int) -> tuple:
        """Jobs with equal keys share one denoising loop."""
        return (self.lm.part, id(self.lm), self.sampler, self.steps, self.guidance, samples, self.style is None)

    def sampling_plan(self, samples: int) -> SamplingPlan:
        scheduler = make_scheduler(self.sampler, NoiseSchedule(self.lm.config["diffusion"]["n_steps"]))
        return SamplingPlan(scheduler, steps=self.steps, guidance=self.guidance, samples=samples,
                            bounds=self.lm.bounds)

    def clip(self, feats, n_frames: int, samples: int, seed: int) -> Clip:
        lm = self.lm
        with torch.inference_mode():
            cond = lm.model.condition(feats, n_frames)
        style = None
        if self.style is not None:
            style = torch.full((samples,), _style_index(lm, self.style), dtype=torch.long)
        return Clip(cond, torch.Generator().manual_seed(seed),
                    known=lm.to_model_space(self.values, self.template) if self.edited else None,
                    mask=torch.from_numpy(self.mask) if self.edited else None,
                    blend_frames=self.blend_s * lm.fps, bridge_frames=EDIT_BRIDGE_S[lm.part] * lm.fps,
                    blend_every_step=EDIT_BLEND_EVERY_STEP[lm.part], style=style)

    def finish(self, x: torch.Tensor) -> np.ndarray:
        out = self.lm.from_model_space(x, self.template)
        out = self._healed(out)
        if self.edited:
            # x0 is pasted exactly in model space; paste the user's values too, so the round trip
            # through normalisation cannot move a keyframe by a float ulp.
            out[:, self.mask] = self.values[self.mask].astype(np.float32)
        return out

    def _healed(self, face: np.ndarray) -> np.ndarray:
        """A default-head model's blinks without folded or over-stretched triangles (assets.healing):
        the model learned the shipped eyeBlink targets, which fold the eye corners. Known frames
        stay the model's (they are pasted next), their neighbours ease in over the edit blend."""
        if not self._heals():
            return face
        gate = known_gate(self.mask if self.edited else None, face.shape[1], self.blend_s * self.lm.fps)
        return healed_blinks().apply(face, self.template, gate)

    def provenance(self, seed: int) -> dict:
        return {"model": str(self.lm.path), "model_sha256": self.lm.sha256, "sampler": self.sampler,
                "steps": self.steps, "guidance": self.guidance, "seed": seed,
                "audio_encoder": self.lm.encoder_spec[0], "style": self.style,
                "edit_blend_s": self.blend_s, "edit_bridge_s": EDIT_BRIDGE_S[self.lm.part],
                "blink_healing": healed_blinks_digest() if self._heals() else None}

    def _heals(self) -> bool:
        return self.lm.part == "face" and healed_blinks().applies_to(self.lm.template)


def _style_index(lm: LoadedModel, style: str | None) -> int | None:
    if style is None:
        return None
    styles = lm.config.get("styles", [])
    if style not in styles:
        raise ModelError(f"style {style!r} not in {lm.path} (has: {', '.join(styles) or 'none'})")
    return styles.index(style)
