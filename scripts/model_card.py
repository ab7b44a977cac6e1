"""Measure the figures of docs/model_card.md for a pair of trained models.

    .venv/bin/python scripts/model_card.py --data /work/corpus [--model DIR] [--out docs/model_card]

Writes ``<out>.json`` (every figure, with the settings that produced it) and ``<out>_sweep.svg``
(Lip-Sync and Div^L against the guidance scale, like the paper's Fig. 8), and prints the tables.
Sections (``--only``; ``--update`` keeps the others of an existing JSON): the guidance sweep on the
test split and on the held-out TTS voice (``sweeps``), rows at the paper's sampling setting
(ancestral, 500 steps, s = 0.5 and s = 1: ``paper_setting``), the face at its own default sampler
for a few scales (``default_setting``: open vowels and closures), the corpus' style-ambiguity
Lip-Sync floor, head keyframe / in-between edit accuracy and seams (``head_edits``), head rotation
statistics beside the ground truth (``head_statistics``), long lines (``long_lines``) and the head
personalised on a minute-long take of each actor by ``difface personalize``, its spread fitted and
fine-tuned whole (``head_personalisation``).
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from difface_usd import evaluation, metrics
from difface_usd.atomic import write_text
from difface_usd.datasets import open_dataset


PAPER_GUIDANCE = 0.5   # the paper's default scale, measured at its sampler (DDPM, 500 steps)
SECTIONS = ("sweeps", "paper_setting", "default_setting", "style_ambiguity_floor", "head_edits",
            "head_statistics", "long_lines", "head_personalisation")


def sweep(models, data: str, split: str, scales, samples: int, steps: int, sampler: str, limit: int | None):
    dataset = open_dataset(data, split=split)
    t0 = time.perf_counter()
    reports = evaluation.guidance_sweep(models, dataset, scales, samples=samples, steps=steps,
                                        sampler=sampler, limit=limit)
    return {"split": split, "clips": min(len(dataset), limit or len(dataset)), "samples": samples,
            "sampler": sampler, "steps": steps, "seconds": round(time.perf_counter() - t0, 1),
            "rows": [{"guidance": r.guidance, **r.summary()} for r in reports]}


def default_setting(models, data: str, split: str, scales, limit: int | None):
    """The face at its own default sampler and steps (the shipped setting) for each scale: open-vowel
    and bilabial rates and Lip-Sync, one sample per clip."""
    from difface_usd.engine.api import Models

    face = models.face
    dataset = open_dataset(data, split=split)
    t0 = time.perf_counter()
    reports = evaluation.guidance_sweep(Models(face=face, source=models.source), dataset, scales, samples=1, limit=limit)
    return {"split": split, "clips": min(len(dataset), limit or len(dataset)), "samples": 1,
            "sampler": face.config["defaults"]["sampler"], "steps": face.config["defaults"]["steps"],
            "default_guidance": face.config["defaults"]["guidance"], "seconds": round(time.perf_counter() - t0, 1),
            "rows": [{"guidance": r.guidance, **r.summary()} for r in reports]}


def head_statistics(models, data: str, split: str, limit: int | None):
    """Head rotation statistics per axis at the head model's defaults, beside the ground truth's
    (``evaluation.HEAD_METRICS``), and beat alignment."""
    from difface_usd.engine.api import Models

    dataset = open_dataset(data, split=split)
    t0 = time.perf_counter()
    report = evaluation.evaluate(Models(head=models.head, source=models.source), dataset, limit=limit)
    summary = report.summary()
    keys = [*evaluation.HEAD_METRICS, "ba", "ba_gt"]
    return {"split": split, "clips": len(report.clips), "seconds": round(time.perf_counter() - t0, 1),
            **{k: round(summary[k], 3) for k in keys if k in summary}}


def _write_actor_take(actor: dict, folder: Path, seconds: float, seed: int) -> Path:
    """A continuous take of a corpus actor (``corpus.takes``: new sentences in its voice, its
    style's motion over the whole recording) as a USD take file: face points, line, head on /Take."""
    import soundfile as sf

    from difface_usd.assets import default_head
    from difface_usd.corpus.format import SAMPLE_RATE
    from difface_usd.corpus.motion import FPS
    from difface_usd.corpus.style import SpeakingStyle
    from difface_usd.corpus.takes import continuous_take
    from difface_usd.corpus.tts import Voice
    from difface_usd.stage.take import write_take

    take = continuous_take(Voice(**actor["voice"]), SpeakingStyle(**actor["style"]), seconds=seconds, seed=seed)
    head = default_head()
    sf.write(str(folder / "take.wav"), take.audio, SAMPLE_RATE)
    write_take(folder / "take.usda", vertices=head.pose(take.weights).astype(np.float32), faces=head.faces,
               tcps=FPS, audio=str(folder / "take.wav"), rest=head.points, head=take.head)
    return folder / "take.usda"


def _write_clip_takes(clips, folder: Path, seconds: float) -> list[Path]:
    """The first of ``clips`` long enough for a take, each as a USD take file (face points, line,
    head rotation on /Take), until they hold ``seconds``."""
    import soundfile as sf

    from difface_usd.assets import default_head
    from difface_usd.stage.take import MIN_TAKE_S, write_take

    takes, total, faces = [], 0.0, default_head().faces
    for clip in clips:
        if total >= seconds:
            break
        if clip.n_frames / clip.fps < MIN_TAKE_S + 0.1:
            continue
        sf.write(str(folder / f"{clip.id}.wav"), clip.audio, clip.sample_rate)
        write_take(folder / f"{clip.id}.usda", vertices=clip.vertices, faces=faces, tcps=clip.fps,
                   audio=str(folder / f"{clip.id}.wav"), rest=clip.template, head=clip.head)
        takes.append(folder / f"{clip.id}.usda")
        total += clip.n_frames / clip.fps
    return takes


TAKE_KINDS = ("clips", "continuous")   # the actor's own first corpus clips, or one new continuous take


def head_personalisation(models, data: str, split: str, take_seconds: float, steps: int, samples: int) -> dict:
    """Per actor of ``split`` and per kind of take (TAKE_KINDS, ``take_seconds`` each): its head
    personalised by ``personalize`` (``--part head``) in each of ``HEAD_MODES`` (the spread fitted,
    or the whole head fine-tuned for ``steps``), then scored at the head's defaults (``samples``
    per clip) on the actor's clips the take does not hold, generalised and personalised, beside
    the ground truth's."""
    import tempfile

    from difface_usd.corpus.format import read_manifest
    from difface_usd.engine.api import Models, load_models
    from difface_usd.personalize import HEAD_MODES, PersonalizeRequest, personalize

    dataset = open_dataset(data, split=split)
    clips = [dataset[i] for i in range(len(dataset))]
    actors = read_manifest(Path(data))["actors"]
    out = {"split": split, "takeSeconds": take_seconds, "steps": steps, "samples": samples, "actors": {}}

    def scored(head, held_out) -> dict:
        figures = evaluation.evaluate(Models(head=head, source=models.source), held_out, samples=samples).summary()
        return {k: round(figures[k], 3) for k in evaluation.HEAD_METRICS if k in figures}

    for index, actor in enumerate(sorted({c.subject for c in clips})):
        mine = [c for c in clips if c.subject == actor]
        out["actors"][actor] = {}
        for kind in TAKE_KINDS:
            with tempfile.TemporaryDirectory() as tmp:
                takes = (_write_clip_takes(mine, Path(tmp), take_seconds) if kind == "clips"
                         else [_write_actor_take(actors[actor], Path(tmp), take_seconds, seed=index)])
                held_out = [c for c in mine if c.id not in {p.stem for p in takes}]
                row = {"takes": len(takes), "heldOutClips": len(held_out), "generalised": scored(models.head, held_out)}
                for mode in HEAD_MODES:
                    t0 = time.perf_counter()
                    summary = personalize(PersonalizeRequest([str(t) for t in takes], str(Path(tmp) / mode),
                                                             parts=("head",), steps=steps, head_mode=mode,
                                                             base=models.source or None))
                    seconds = round(time.perf_counter() - t0, 1)
                    row[mode] = {"seconds": seconds, "gain": summary.head_gain,
                                 **scored(load_models(Path(tmp) / mode).head, held_out)}
                row["takeSeconds"] = round(sum(t["seconds"] for t in summary.takes), 1)
            out["actors"][actor][kind] = row
    return out


def long_lines(models, data: str, seconds) -> dict:
    """Head statistics of test-split speech joined into one line, and its per-minute means."""
    dataset = open_dataset(data, split="test")
    out = {}
    for sec in seconds:
        t0 = time.perf_counter()
        out[f"{sec:g}"] = {**evaluation.long_line_head(models, dataset, sec, window_s=60.0 if sec >= 120 else 15.0),
                           "seconds_to_run": round(time.perf_counter() - t0, 1)}
    return out


def seam_figures(head: np.ndarray, mask: np.ndarray) -> dict:
    """Frame-to-frame rotation (degrees) at the steps that enter or leave a known frame, against the
    other steps of the same clip: ``ratio`` = mean boundary step / mean interior step (1 = the
    boundaries move like the rest of the clip) and ``peak`` = largest boundary step / the interior
    steps' 99th percentile."""
    step = metrics.rotation_angle_deg(head[1:], head[:-1])
    at = np.zeros(len(step), bool)
    at[np.flatnonzero(mask[1:] != mask[:-1])] = True
    if not at.any() or at.all():
        return {"ratio": float("nan"), "peak": float("nan")}
    interior = step[~at]
    return {"ratio": float(step[at].mean() / max(interior.mean(), 1e-9)),
            "peak": float(step[at].max() / max(np.percentile(interior, 99), 1e-9))}


def head_edit_accuracy(models, data: str, split: str, limit: int, steps: int | None, sampler: str | None):
    """Keyframes every 30 frames, and an in-between (middle half regenerated), from ground-truth heads,
    with the default edit blend and with pasting only (blend 0).

    Reports the worst angle between result and keyframe (degrees) and the seam figures of
    ``seam_figures`` (mean ratio and worst peak over clips), beside the same figures of the ground
    truth itself at the same boundaries (what a seamless result looks like).
    """
    from difface_usd.engine.api import EDIT_BLEND_S, Edits, synthesize

    dataset = open_dataset(data, split=split)
    variants = {"blend": None, "paste_only": 0.0}
    kinds = ("keyframe", "in_between")
    acc = {k: {v: {"err": [], "ratio": [], "peak": []} for v in (*variants, "ground_truth")} for k in kinds}
    n_clips = min(limit, len(dataset))
    for i in range(n_clips):
        clip = dataset[i]
        gt = clip.head.astype(np.float32)
        n = len(gt)
        masks = {"keyframe": np.zeros(n, bool), "in_between": np.ones(n, bool)}
        masks["keyframe"][::30] = True
        masks["in_between"][n // 4: 3 * n // 4] = False
        for kind, mask in masks.items():
            for name, fig in seam_figures(gt, mask).items():
                acc[kind]["ground_truth"][name].append(fig)
            for variant, blend in variants.items():
                res = synthesize((clip.audio, clip.sample_rate), model=models, seed=i, parts=("head",),
                                 steps=steps, sampler=sampler,
                                 edits=Edits(head_values=gt, head_mask=mask, head_blend_s=blend))
                head = res.head[0][:n]
                rec = acc[kind][variant]
                rec["err"].append(float(metrics.rotation_angle_deg(head[mask], gt[mask]).max()))
                for name, fig in seam_figures(head, mask).items():
                    rec[name].append(fig)
    out = {"clips": n_clips, "steps": steps, "sampler": sampler, "blend_s": EDIT_BLEND_S["head"]}
    for kind in kinds:
        out[kind] = {}
        for variant, rec in acc[kind].items():
            fig = {"seam_ratio": round(float(np.nanmean(rec["ratio"])), 3),
                   "seam_peak_max": round(float(np.nanmax(rec["peak"])), 3)}
            if rec["err"]:
                fig["max_err_deg"] = round(max(rec["err"]), 4)
            out[kind][variant] = fig
    return out


def sweep_svg(sweeps: list[dict], path: Path) -> None:
    """Lip-Sync (left axis) and Div^L (right axis) against s, one pair of lines per split."""
    w, h, pad = 560, 340, 56
    colours = ["#1f77b4", "#d62728", "#2ca02c"]
    parts = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{w}" height="{h}" font-family="sans-serif" '
             f'font-size="12"><rect width="{w}" height="{h}" fill="white"/>']
    ls_max = max(r["lip_sync_mm"] for s in sweeps for r in s["rows"]) * 1.1
    dv_max = max(r.get("div_l_mm", 0.0) for s in sweeps for r in s["rows"]) * 1.1 or 1.0

    def xy(s, v, vmax):
        return pad + s * (w - 2 * pad), h - pad - v / vmax * (h - 2 * pad)

    parts.append(f'<line x1="{pad}" y1="{h-pad}" x2="{w-pad}" y2="{h-pad}" stroke="black"/>')
    parts.append(f'<line x1="{pad}" y1="{pad}" x2="{pad}" y2="{h-pad}" stroke="black"/>')
    parts.append(f'<line x1="{w-pad}" y1="{pad}" x2="{w-pad}" y2="{h-pad}" stroke="black"/>')
    for k in range(6):
        s = k / 5
        x, _ = xy(s, 0, 1)
        parts.append(f'<text x="{x:.0f}" y="{h-pad+16}" text-anchor="middle">{s:.1f}</text>')
        _, y = xy(0, ls_max * k / 5, ls_max)
        parts.append(f'<text x="{pad-6}" y="{y+4:.0f}" text-anchor="end">{ls_max*k/5:.1f}</text>')
        parts.append(f'<text x="{w-pad+6}" y="{y+4:.0f}">{dv_max*k/5:.2f}</text>')
    parts.append(f'<text x="{w/2}" y="{h-12}" text-anchor="middle">guidance scale s</text>')
    parts.append(f'<text x="14" y="{h/2}" transform="rotate(-90 14 {h/2})" text-anchor="middle">'
                 'Lip-Sync (mm, solid)</text>')
    parts.append(f'<text x="{w-10}" y="{h/2}" transform="rotate(90 {w-10} {h/2})" text-anchor="middle">'
                 'Div^L (mm, dashed)</text>')
    for c, s in zip(colours, sweeps):
        rows = sorted(s["rows"], key=lambda r: r["guidance"])
        for key, vmax, dash in (("lip_sync_mm", ls_max, ""), ("div_l_mm", dv_max, ' stroke-dasharray="5,4"')):
            pts = " ".join("%.1f,%.1f" % xy(r["guidance"], r.get(key, 0.0), vmax) for r in rows)
            parts.append(f'<polyline points="{pts}" fill="none" stroke="{c}" stroke-width="2"{dash}/>')
        y = pad - 30 + 14 * sweeps.index(s)
        parts.append(f'<text x="{pad+8}" y="{y}" fill="{c}">{s["split"]}</text>')
    parts.append("</svg>")
    write_text(path, "\n".join(parts) + "\n")


def measure(models, args, only: set[str], scales: list[float]) -> dict:
    """The sections named in ``only``, each measured on ``--splits`` (default: test and unseen voice)."""
    splits = args.splits.split(",")
    result = {}
    if "sweeps" in only:
        result["sweeps"] = [sweep(models, args.data, split, scales, args.samples, args.steps, "ddim", args.limit)
                            for split in splits]
    if "paper_setting" in only:
        result["paper_setting"] = [sweep(models, args.data, split, sorted({PAPER_GUIDANCE, 1.0}), 2, 500, "ddpm",
                                         args.paper_limit) for split in splits]
    if "default_setting" in only:
        default_scales = [float(s) for s in args.default_scales.split(",")]
        result["default_setting"] = [default_setting(models, args.data, split, default_scales, args.limit)
                                     for split in splits]
    if "style_ambiguity_floor" in only:
        from difface_usd.corpus.stats import style_ambiguity

        result["style_ambiguity_floor"] = {split: style_ambiguity(args.data, split) for split in splits}
    if "head_edits" in only:
        result["head_edits"] = {split: head_edit_accuracy(models, args.data, split, args.head_limit, None, None)
                                for split in splits}
    if "head_statistics" in only:
        result["head_statistics"] = [head_statistics(models, args.data, split, args.limit) for split in splits]
    if "long_lines" in only:
        result["long_lines"] = long_lines(models, args.data, [float(s) for s in args.long_seconds.split(",")])
    if "head_personalisation" in only:
        result["head_personalisation"] = [head_personalisation(models, args.data, split, args.take_seconds,
                                                               args.tune_steps, args.samples) for split in splits]
    return result


def _shown(path: Path) -> str:
    """A model path as the card shows it: relative to the current folder when inside it (the
    checked-in JSON names no machine's folders)."""
    path = Path(path).resolve()
    return str(path.relative_to(Path.cwd())) if path.is_relative_to(Path.cwd()) else str(path)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--data", required=True, help="corpus folder (difface corpus build)")
    ap.add_argument("--model", default=None, help="model folder (default: the shipped models)")
    ap.add_argument("--out", default="docs/model_card", help="output stem for .json and _sweep.svg")
    ap.add_argument("--scales", default="0,0.1,0.3,0.5,0.7,1.0")
    ap.add_argument("--samples", type=int, default=3)
    ap.add_argument("--steps", type=int, default=50, help="DDIM steps for the sweep")
    ap.add_argument("--limit", type=int, default=None, help="clips per split (default: all)")
    ap.add_argument("--paper-limit", type=int, default=8, help="clips for the 500-step ancestral row")
    ap.add_argument("--head-limit", type=int, default=12)
    ap.add_argument("--default-scales", default="0.5,0.7,0.8,1.0",
                    help="scales for the face at its default sampler (open vowels, closures)")
    ap.add_argument("--long-seconds", default="60,600", help="lengths of the long-line head check")
    ap.add_argument("--splits", default="test,unseen_voice", help="splits to measure each section on")
    ap.add_argument("--take-seconds", type=float, default=60.0,
                    help="head_personalisation: seconds of each actor's take given to difface personalize")
    ap.add_argument("--tune-steps", type=int, default=1000, help="head_personalisation: fine-tuning steps")
    ap.add_argument("--only", default=",".join(SECTIONS), help="sections to measure: " + ", ".join(SECTIONS))
    ap.add_argument("--update", action="store_true",
                    help="keep the other sections of an existing <out>.json (each records its own settings)")
    args = ap.parse_args(argv)

    from difface_usd.engine.api import load_models

    models = load_models(args.model)
    scales = [float(s) for s in args.scales.split(",")]
    result = {"model": {p: {"path": _shown(models.get(p).path), "sha256": models.get(p).sha256,
                            **models.get(p).sampling_config,
                            "training": models.get(p).config.get("training", {})} for p in ("face", "head")},
              "command": "python scripts/model_card.py " + " ".join(argv if argv is not None else sys.argv[1:])}
    only = set(args.only.split(","))
    if only - set(SECTIONS):
        ap.error(f"unknown sections {sorted(only - set(SECTIONS))}; choose from {', '.join(SECTIONS)}")
    result.update(measure(models, args, only, scales))
    result["commands"] = {k: result["command"] for k in only}           # which run measured each section
    # the weights and the audio window (checkpoint JSON) that measured each section
    result["section_models"] = {k: {p: models.get(p).sha256 for p in ("face", "head")}
                                   | {"audio_windows": {p: models.get(p).sampling_config["audio_encoder"]["config"]
                                                        for p in ("face", "head")}} for k in only}
    out = Path(args.out)
    json_path = out.with_name(out.name + ".json")
    if args.update and json_path.is_file():   # read at the end: runs of other sections may have written it
        previous = json.loads(json_path.read_text())
        result = {**previous, **result,
                  "commands": {**previous.get("commands", {}), **result["commands"]},
                  "section_models": {**previous.get("section_models", {}), **result["section_models"]}}
    out.parent.mkdir(parents=True, exist_ok=True)
    write_text(json_path, json.dumps(result, indent=2) + "\n")
    if "sweeps" in only:
        sweep_svg(result["sweeps"], out.with_name(out.name + "_sweep.svg"))
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
