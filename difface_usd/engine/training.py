"""Training and fine-tuning of the face and head denoisers on any ``MotionDataset``.

Loss: x0 MSE (face: bilabial-closure frames weighted up when the clip carries phoneme timings)
+ ``velocity_weight`` x velocity MSE (+ a known-frame loss for the head). Audio features are
computed once per clip and cached; the projected condition is zeroed for ``audio_dropout`` of the
samples, which is what classifier-free guidance needs. Every step draws from a generator seeded
by ``(seed, step)``, so a resumed run continues exactly where an uninterrupted one would.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Callable, Sequence

import numpy as np
import torch

from difface_usd import __version__
from difface_usd.datasets.base import Clip
from difface_usd.errors import DiffaceError, ModelError, TopologyError

from .checkpoints import (PARTS, load_model, load_tensors, model_state, model_tensors, paths_for, save_model,
                          save_tensors, sha256_array)
from .diffusion import NoiseSchedule
from .models import Denoiser, FaceDenoiser, HeadDenoiser

CLOSURE_PHONEMES = {"p", "b", "m"}   # bilabials: the short closures plain MSE smooths away
HEAD_STD_FLOOR = 1e-3


# Fine-tuning a new style: which parameters train (prefixes of their names; "" = all).
TUNE_MODES = {"style": ("style.",), "style+decoder": ("style.", "decoder."), "full": ("",)}


@dataclass
class TrainConfig:
    part: str                              # "face" or "head"
    steps: int = 2000                      # total optimiser steps (a resumed run continues to this)
    batch_size: int = 16
    window: int | None = None              # frames per training window: 30 face, 288 head
    lr: float = 1e-4
    velocity_weight: float = 10.0
    known_weight: float = 1.0              # head: extra loss on the known (pasted) frames
    closure_weight: float = 5.0            # face: weight of bilabial-closure frames
    audio_dropout: float = 0.1
    channels: list[int] | None = None      # None = the part's default
    styles: bool = False                   # one style vector per training subject
    diffusion_steps: int = 500
    sampler: str = "ddpm"                  # defaults written into the checkpoint
    sample_steps: int = 500
    guidance: float | None = None          # None = 0.5 face (paper), 1.0 head
    encoder: str = "whisper-tiny.en"
    encoder_config: dict = field(default_factory=dict)
    val_every: int = 100
    save_every: int = 500
    seed: int = 0
    init: str | None = None                # fine-tune from this checkpoint
    new_style: str | None = None           # with init: add this style, train only style + decoder
    tune: str = "style+decoder"            # with new_style: what trains (TUNE_MODES)

    def __post_init__(self):
        if self.tune not in TUNE_MODES:
            raise ValueError(f"tune must be one of {', '.join(TUNE_MODES)}, got {self.tune!r}")
        if self.part not in PARTS:
            raise ValueError(f"part must be one of {', '.join(PARTS)}, got {self.part!r}")
        if self.window is None:
            self.window = 30 if self.part == "face" else 288
        if self.guidance is None:
            self.guidance = 0.5 if self.part == "face" else 1.0


@dataclass
class PreparedClip:
    id: str
    features: torch.Tensor        # [T, A] frozen encoder features
    target: torch.Tensor          # [T, D] normalised motion (face: displacement / scale)
    weights: torch.Tensor         # [T] per-frame loss weight
    style: int                    # index into the model's styles, -1 = none


# ---------------------------------------------------------------------------------------------
# data preparation

def _clip_track(clip: Clip, part: str) -> np.ndarray:
    track = clip.vertices if part == "face" else clip.head
    if track is None or clip.audio is None or clip.sample_rate is None:
        raise DiffaceError(f"clip {clip.id!r} has no audio or no {part} track")
    return np.asarray(track, dtype=np.float32)


def closure_weights(clip: Clip, n_frames: int, weight: float) -> np.ndarray:
    """Per-frame weights: ``weight`` on frames inside a p/b/m phoneme of ``clip.meta['phonemes']``."""
    w = np.ones(n_frames, dtype=np.float32)
    times = np.arange(n_frames) / clip.fps
    for label, start, end in clip.meta.get("phonemes", ()):
        if str(label).strip().lower().rstrip("012") in CLOSURE_PHONEMES:
            w[(times >= start) & (times < end)] = weight
    return w


def face_normalisation(clips: Sequence[Clip]) -> tuple[np.ndarray, float]:
    """Template (first clip's) and the global RMS of displacements from each clip's own template."""
    template = _template(clips[0])
    total, count = 0.0, 0
    for clip in each_clip(clips):
        disp = _clip_track(clip, "face") - _template(clip)
        total += float(np.square(disp, dtype=np.float64).sum())
        count += disp.size
    return template, max(math.sqrt(total / max(count, 1)), 1e-6)


def head_normalisation(clips: Sequence[Clip]) -> tuple[np.ndarray, np.ndarray]:
    poses = np.concatenate([_clip_track(c, "head") for c in each_clip(clips)]).astype(np.float64)
    return poses.mean(0).astype(np.float32), np.maximum(poses.std(0), HEAD_STD_FLOOR).astype(np.float32)


def each_clip(clips: Sequence[Clip]):
    """Clips one at a time by index (a lazy ``MotionDataset`` reads each on demand)."""
    return (clips[i] for i in range(len(clips)))


def _subjects(clips: Sequence[Clip]) -> set[str]:
    known = getattr(clips, "subjects", None)
    return set(known) if known is not None else {c.subject for c in each_clip(clips)}


def _template(clip: Clip) -> np.ndarray:
    return np.asarray(clip.template if clip.template is not None else clip.vertices[0], dtype=np.float32)


def prepare_clips(clips: Sequence[Clip], part: str, encoder, norm: dict, styles: list[str],
                  closure_weight: float, fixed_style: int | None = None,
                  n_vertices: int | None = None) -> list[PreparedClip]:
    from .audio import encode_clip

    out = []
    for clip in each_clip(clips):
        track = _clip_track(clip, part)
        n = track.shape[0]
        if part == "face":
            if n_vertices is not None and track.shape[1] != n_vertices:
                raise TopologyError(f"clip {clip.id!r} has {track.shape[1]} vertices, the model {n_vertices}")
            target = ((track - _template(clip)) / norm["scale"]).reshape(n, -1)
            weights = closure_weights(clip, n, closure_weight)
        else:
            target = (track - np.asarray(norm["mean"], np.float32)) / np.asarray(norm["std"], np.float32)
            weights = np.ones(n, np.float32)
        style = fixed_style if fixed_style is not None else (styles.index(clip.subject) if clip.subject in styles else -1)
        feats = encode_clip(encoder, clip.audio, clip.sample_rate, n)
        out.append(PreparedClip(clip.id, feats, torch.from_numpy(np.ascontiguousarray(target, np.float32)),
                                torch.from_numpy(weights), style))
    return out


# ---------------------------------------------------------------------------------------------
# batches, masks and losses

def draw_batch(clips: list[PreparedClip], window: int, batch: int, gen: torch.Generator) -> dict:
    """Random windows of ``window`` frames, or shorter where the data is.

    When every clip holds a window, samples pick clips uniformly. Otherwise the batch's first clip
    sets its window (``min(window, its length)``) and the other samples come from the clips at
    least that long. (Taking the shortest clip of the whole set instead trained the first shipped
    head model on 19-frame windows, 0.6 s, where it was meant to see 288: one one-word reply in the
    corpus set the window of every batch.)
    """
    lengths = torch.tensor([c.target.shape[0] for c in clips])
    if int(lengths.min()) >= window:
        idx = torch.randint(len(clips), (batch,), generator=gen).tolist()
    else:
        first = int(torch.randint(len(clips), (1,), generator=gen))
        window = min(window, int(lengths[first]))
        fits = torch.nonzero(lengths >= window).squeeze(1)
        idx = [first] + fits[torch.randint(len(fits), (batch - 1,), generator=gen)].tolist()
    parts = {"features": [], "target": [], "weights": [], "style": []}
    for i in idx:
        c = clips[i]
        s = int(torch.randint(c.target.shape[0] - window + 1, (1,), generator=gen))
        parts["features"].append(c.features[s:s + window])
        parts["target"].append(c.target[s:s + window])
        parts["weights"].append(c.weights[s:s + window])
        parts["style"].append(c.style)
    out = {k: torch.stack(v) for k, v in parts.items() if k != "style"}
    out["style"] = torch.tensor(parts["style"]) if min(parts["style"]) >= 0 else None
    return out


def random_head_masks(batch: int, n: int, gen: torch.Generator) -> torch.Tensor:
    """Per sample one of: no mask (20%), sparse keyframes (40%: the hardest case, so the most
    frequent), an in-between gap (20%), extrapolation from a known prefix or suffix (20%).
    True = known."""
    masks = torch.zeros(batch, n, dtype=torch.bool)
    kinds = torch.multinomial(torch.tensor([0.2, 0.4, 0.2, 0.2]), batch, replacement=True, generator=gen).tolist()
    for b, kind in enumerate(kinds):
        if kind == 1:
            k = int(torch.randint(1, max(2, n // 8 + 1), (1,), generator=gen))
            masks[b, torch.randperm(n, generator=gen)[:k]] = True
        elif kind == 2:
            gap = int(torch.randint(max(1, n // 8), max(2, 3 * n // 4), (1,), generator=gen))
            start = int(torch.randint(1, max(2, n - gap), (1,), generator=gen))
            masks[b] = True
            masks[b, start:start + gap] = False
        elif kind == 3:
            k = int(torch.randint(max(1, n // 8), max(2, n // 2), (1,), generator=gen))
            if torch.rand(1, generator=gen).item() < 0.5:
                masks[b, :k] = True
            else:
                masks[b, n - k:] = True
    return masks


def diffusion_loss(model: Denoiser, batch: dict, schedule: NoiseSchedule, cfg: TrainConfig,
                   gen: torch.Generator, audio_dropout: float | None = None,
                   timesteps: torch.Tensor | None = None) -> torch.Tensor:
    x0 = batch["target"]
    b, n, _ = x0.shape
    t = timesteps if timesteps is not None else torch.randint(schedule.n_steps, (b,), generator=gen)
    a, s = (torch.from_numpy(c).float()[:, None, None] for c in schedule.q_coefficients(t.numpy()))
    x_t = torch.randn(x0.shape, generator=gen).mul_(s).add_(a * x0)
    p_drop = cfg.audio_dropout if audio_dropout is None else audio_dropout
    keep = torch.rand(b, generator=gen) >= p_drop
    cond = model.condition(batch["features"], n, keep)
    mask = random_head_masks(b, n, gen) if cfg.part == "head" else None
    pred = model(x_t, t, cond, batch["style"], known=x0, mask=mask)
    err = pred - x0
    per_frame = err.square().mean(-1)
    w = batch["weights"]
    loss = (per_frame * w).sum() / w.sum()
    loss = loss + cfg.velocity_weight * err.diff(dim=1).square().mean()   # = MSE of the velocities
    if mask is not None and mask.any():
        loss = loss + cfg.known_weight * per_frame[mask].mean()
    return loss


# ---------------------------------------------------------------------------------------------
# the loop

def _split(clips: Sequence[Clip]) -> tuple[list[Clip], list[Clip]]:
    """Clips marked ``meta['split'] == 'val'`` validate; otherwise every tenth clip (at least one)."""
    clips = list(each_clip(clips))
    marked = [c for c in clips if c.meta.get("split") == "val"]
    if marked:
        return [c for c in clips if c.meta.get("split") != "val"], marked
    if len(clips) < 2:
        return clips, []
    n_val = max(1, len(clips) // 10)
    return clips[:-n_val], clips[-n_val:]


def _build(cfg: TrainConfig, train_clips: list[Clip], feature_dim: int, styles: list[str]) -> tuple[Denoiser, dict, dict]:
    """Fresh model, its normalisation and extra tensors."""
    n_styles = len(styles)
    if cfg.part == "face":
        template, scale = face_normalisation(train_clips)
        kw = {"channels": cfg.channels} if cfg.channels else {}
        model = FaceDenoiser(template.shape[0], feature_dim, n_styles=n_styles, **kw)
        return model, {"scale": scale}, {"template": torch.tensor(template)}   # a copy: assets are read-only
    mean, std = head_normalisation(train_clips)
    kw = {"channels": cfg.channels} if cfg.channels else {}
    return HeadDenoiser(feature_dim, n_styles=n_styles, **kw), {"mean": mean.tolist(), "std": std.tolist()}, {}


BOUNDS_MARGIN = 0.1   # of the box's size, on each side


def prediction_bounds(model: Denoiser, data: list[PreparedClip], base: dict | None = None) -> dict[str, torch.Tensor]:
    """A box around the training targets, widened by ``BOUNDS_MARGIN`` of its size on each side
    (and at least 0.1 of a normalised unit), for the sampler to keep its x0 prediction in: the
    data's own range where guided-diffusion's ``clip_denoised`` uses [-1, 1]. Without it an
    ancestral (DDPM) chain that drifts off the data can run away: measured with an 8k-step face
    model at s = 1, one frame grew to over a metre. For a linear-input model also the same box
    for ``W_e x0`` (no bias), the only part of x0 that encoder-space sampling carries.
    ``base``: bounds of the checkpoint being fine-tuned, kept as part of the box."""
    targets = [clip.target for clip in data]
    boxes = {"x0": _extent(targets)}
    if model.linear_input:
        with torch.no_grad():
            weight = model.encoder.weight.detach()
            boxes["u0"] = _extent(t @ weight.T for t in targets)
    out = {}
    for name, (lo, hi) in boxes.items():
        pad = (BOUNDS_MARGIN * (hi - lo)).clamp(min=0.1)
        lo, hi = lo - pad, hi + pad
        if base and f"bounds.{name}_low" in base:
            lo, hi = torch.minimum(lo, base[f"bounds.{name}_low"]), torch.maximum(hi, base[f"bounds.{name}_high"])
        out[f"bounds.{name}_low"], out[f"bounds.{name}_high"] = lo.contiguous(), hi.contiguous()
    return out


def _extent(rows) -> tuple[torch.Tensor, torch.Tensor]:
    """Per-column (min, max) over ``[F, D]`` tensors."""
    low = high = None
    for r in rows:
        lo, hi = r.amin(0), r.amax(0)
        low, high = (lo, hi) if low is None else (torch.minimum(low, lo), torch.maximum(high, hi))
    return low, high


def _windowing(cfg: TrainConfig) -> dict:
    """Head models sample long lines in windows of their training window, a quarter of it carried
    over (inside the known-prefix lengths of the extrapolation masks): ``engine/long_lines.py``."""
    return {"window": cfg.window, "overlap": cfg.window // 4} if cfg.part == "head" else {}


def _add_style(model: Denoiser) -> int:
    """Grow the style table by one row (initialised to the mean style) and return its index."""
    width = model.channels[0]
    old = model.style.weight.data if model.style is not None else torch.zeros(0, width)
    table = torch.nn.Embedding(old.shape[0] + 1, width)
    with torch.no_grad():
        table.weight[:-1] = old
        table.weight[-1] = old.mean(0) if old.shape[0] else 0.0
    model.style = table
    model.n_styles = old.shape[0] + 1
    return old.shape[0]


@dataclass
class TrainStep:
    """What ``train``'s ``progress`` callback is given after every optimiser step."""

    part: str
    step: int                     # steps done (a resumed run starts above 0)
    total: int                    # cfg.steps
    loss: float                   # this step's training loss
    val_loss: float | None        # the latest validation loss, None before the first


@dataclass
class _Start:
    """What a run starts from: the model and what its checkpoint records beside the weights."""

    cfg: TrainConfig
    model: Denoiser
    audio_encoder: object         # an audio.AudioEncoder (speech features; not the denoiser's W_e)
    norm: dict
    styles: list[str]
    extra: dict[str, torch.Tensor]   # tensors saved beside the model (template, bounds)
    base: dict = field(default_factory=dict)   # config of the checkpoint fine-tuned from
    fixed_style: int | None = None             # every clip trains this style (--new-style)


def _fresh(cfg: TrainConfig, train_clips: Sequence[Clip]) -> _Start:
    """A new model, normalised on the training clips, its weights drawn from ``cfg.seed`` only."""
    from .audio import get_encoder

    encoder = get_encoder(cfg.encoder, **cfg.encoder_config)
    styles = sorted(_subjects(train_clips)) if cfg.styles else []
    with torch.random.fork_rng():
        torch.manual_seed(cfg.seed)
        model, norm, extra = _build(cfg, train_clips, encoder.feature_dim, styles)
    return _Start(cfg=cfg, model=model, audio_encoder=encoder, norm=norm, styles=styles, extra=extra)


def _fine_tune(cfg: TrainConfig, fps: float) -> _Start:
    """The ``cfg.init`` checkpoint with its encoder, normalisation and schedule (and, with
    ``cfg.new_style``, one more style row: only what ``cfg.tune`` names then trains)."""
    from .audio import get_encoder

    model, base, extra = load_model(cfg.init)
    if base.get("part") != cfg.part:
        raise ModelError(f"{cfg.init} is a {base.get('part')} model, not {cfg.part}")
    if abs(float(base["fps"]) - fps) > 1e-6:
        raise ModelError(f"{cfg.init} runs at {base['fps']} fps, the data at {fps} fps")
    cfg = replace(cfg, diffusion_steps=NoiseSchedule.from_config(base["diffusion"]).n_steps)   # the base schedule
    styles, fixed_style = list(base.get("styles", [])), None
    if cfg.new_style:
        with torch.random.fork_rng():
            torch.manual_seed(cfg.seed)
            fixed_style = _add_style(model)
        styles.append(cfg.new_style)
        for name, p in model.named_parameters():
            p.requires_grad_(name.startswith(TUNE_MODES[cfg.tune]))
    encoder = get_encoder(base["audio_encoder"]["name"], **base["audio_encoder"]["config"])
    return _Start(cfg=cfg, model=model, audio_encoder=encoder, norm=base["normalisation"], styles=styles, extra=extra,
                  base=base, fixed_style=fixed_style)


def _prepare(start: _Start, clips: Sequence[Clip]) -> list[PreparedClip]:
    return prepare_clips(clips, start.cfg.part, start.audio_encoder, start.norm, start.styles,
                         closure_weight=start.cfg.closure_weight, fixed_style=start.fixed_style,
                         n_vertices=getattr(start.model, "n_vertices", None))


def _checkpoint_config(start: _Start, *, fps: float, step: int, val_loss: float | None,
                       n_train: int, n_val: int) -> dict:
    """The JSON written beside the weights (``checkpoints.save_model`` adds format and architecture)."""
    cfg = start.cfg
    config = {
        "part": cfg.part, "fps": fps, "tool_version": __version__,
        "audio_encoder": {"name": start.audio_encoder.name, "config": start.audio_encoder.config()},
        "normalisation": start.norm, "styles": start.styles,
        "diffusion": NoiseSchedule(cfg.diffusion_steps).config(),
        "defaults": {"sampler": cfg.sampler, "steps": min(cfg.sample_steps, cfg.diffusion_steps),
                     "guidance": cfg.guidance, **_windowing(cfg)},
        "training": {**{k: v for k, v in asdict(cfg).items() if k not in ("encoder", "encoder_config")},
                     "completed_steps": step, "val_loss": val_loss,
                     "train_clips": n_train, "val_clips": n_val, "base": start.base.get("training")},
    }
    if cfg.part == "face":
        config["template_sha256"] = sha256_array(start.extra["template"].numpy())
    return config


def train(clips: Sequence[Clip], out_dir: str | Path, cfg: TrainConfig, *,
          val_clips: Sequence[Clip] | None = None,
          progress: Callable[[TrainStep], None] | None = None, log: Callable[[str], None] | None = None) -> Path:
    """Train (or resume, or fine-tune) and write ``out_dir/<part>.safetensors`` + ``.json``.

    A ``<part>.train_state`` file pair beside it (model + Adam state + step) makes the run resumable:
    calling again with the same ``out_dir`` continues to ``cfg.steps``. ``progress`` is called
    with a ``TrainStep`` after every step (the CLI draws its bar from it); ``log`` gets a line
    per validation.
    """
    out_dir = Path(out_dir)
    if val_clips is None:
        train_clips, val_clips = _split(clips)
    else:
        train_clips = clips   # lazy datasets stay lazy: each clip is read when it is prepared
    if not train_clips:
        raise DiffaceError("the training set is empty")
    fps = float(train_clips[0].fps)
    start = _fine_tune(cfg, fps) if cfg.init else _fresh(cfg, train_clips)
    cfg, model = start.cfg, start.model
    train_data, val_data = _prepare(start, train_clips), _prepare(start, val_clips)

    optim = torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=cfg.lr)
    schedule = NoiseSchedule(cfg.diffusion_steps)
    step = _resume(out_dir, cfg.part, model, optim)
    val_loss = None

    def checkpoint() -> Path:
        """The usable model and the resumable state, both written atomically."""
        config = _checkpoint_config(start, fps=fps, step=step, val_loss=val_loss,
                                    n_train=len(train_data), n_val=len(val_data))
        _save_state(out_dir, model, optim, step, cfg)
        fixed = {k: v for k, v in start.extra.items() if not k.startswith("bounds.")}
        save_model(out_dir / cfg.part, model, config, {**fixed, **prediction_bounds(model, train_data, start.extra)})
        return paths_for(out_dir / cfg.part)[0]

    model.train()
    while step < cfg.steps:
        gen = torch.Generator().manual_seed(cfg.seed * 1_000_003 + step)
        loss = diffusion_loss(model, draw_batch(train_data, cfg.window, cfg.batch_size, gen), schedule, cfg, gen)
        optim.zero_grad(set_to_none=True)
        loss.backward()
        optim.step()
        step += 1
        if val_data and (step % cfg.val_every == 0 or step == cfg.steps):
            val_loss = validation_loss(model, val_data, schedule, cfg)
            if log:
                log(f"step {step}: train {loss.item():.4f} val {val_loss:.4f}")
        if step % cfg.save_every == 0 and step < cfg.steps:
            checkpoint()
        if progress:
            progress(TrainStep(cfg.part, step, cfg.steps, loss.item(), val_loss))
    model.eval()
    if val_data and val_loss is None:      # a resume that had no steps left still reports it
        val_loss = validation_loss(model, val_data, schedule, cfg)
    return checkpoint()


@torch.no_grad()
def validation_loss(model: Denoiser, data: list[PreparedClip], schedule: NoiseSchedule, cfg: TrainConfig,
                    batches: int = 4) -> float:
    """Mean loss on fixed windows, timesteps and noise (seeded), without audio dropout."""
    was_training = model.training
    model.eval()
    gen = torch.Generator().manual_seed(12345)
    total = 0.0
    for _ in range(batches):
        batch = draw_batch(data, cfg.window, cfg.batch_size, gen)
        total += float(diffusion_loss(model, batch, schedule, cfg, gen, audio_dropout=0.0))
    model.train(was_training)
    return total / batches


# ---------------------------------------------------------------------------------------------
# resumable state (safetensors + JSON, never pickles)

def _save_state(out_dir: Path, model: Denoiser, optim: torch.optim.Adam, step: int, cfg: TrainConfig) -> None:
    tensors = model_tensors(model)
    names = {id(p): n for n, p in model.named_parameters()}
    for group in optim.param_groups:
        for p in group["params"]:
            st = optim.state.get(p)
            if st:
                n = names[id(p)]
                tensors[f"adam.{n}.exp_avg"] = st["exp_avg"]
                tensors[f"adam.{n}.exp_avg_sq"] = st["exp_avg_sq"]
                tensors[f"adam.{n}.step"] = torch.as_tensor(st["step"], dtype=torch.float32).reshape(1)
    tensors["step"] = torch.tensor([step], dtype=torch.int64)
    save_tensors(out_dir / f"{cfg.part}.train_state", tensors, {"step": step, "config": asdict(cfg),
                                                 "architecture": model.architecture()})


def _resume(out_dir: Path, part: str, model: Denoiser, optim: torch.optim.Adam) -> int:
    st_path, json_path = paths_for(out_dir / f"{part}.train_state")
    if not st_path.is_file():
        return 0
    tensors, meta = load_tensors(st_path)
    if meta.get("architecture") != model.architecture():
        raise ModelError(f"{st_path} was written by a different architecture; use a new --out folder")
    model.load_state_dict(model_state(tensors))
    params = dict(model.named_parameters())
    trainable = {id(p) for g in optim.param_groups for p in g["params"]}
    for n, p in params.items():
        if id(p) in trainable and f"adam.{n}.exp_avg" in tensors:
            optim.state[p] = {"step": tensors[f"adam.{n}.step"].reshape(()).clone(),
                              "exp_avg": tensors[f"adam.{n}.exp_avg"].clone(),
                              "exp_avg_sq": tensors[f"adam.{n}.exp_avg_sq"].clone()}
    return int(tensors["step"][0])


def read_config(path: str | Path) -> dict:
    return json.loads(paths_for(path)[1].read_text())
