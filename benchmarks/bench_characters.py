"""Bound characters against the default head: lip agreement, closures, stray motion, triangle
health and the cost of the transfer, all through ``process_stage`` on real stages.

The remeshed default head (VTK decimate + subdivide: another vertex count and order) and the
stylised head (wider mouth, bigger eyes, longer jaw, 10x, Z-up, eyeballs and a shoulder piece)
are made with ``difface_usd.characters.make``, bound, and processed with the bundled demo line
and the same seed as a shot of the default head itself (30 tcps: no resampling between them).

    .venv/bin/python benchmarks/bench_characters.py [--seed 0] [--steps N --sampler ddim]
        [--data CORPUS --split unseen_voice --clips N]

With ``--data``, also the model card's closure and open-vowel rules over corpus clips: each clip
synthesized once on the default head (model defaults), carried onto each character through its
binding, and scored on the default head's and on the character's derived lip midlines.
"""
from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

TCPS = 30.0
REPEATS = 5                 # transfer + fold guard timings: the median of this many


def composed_points(shot: Path, prim: str) -> np.ndarray:
    from pxr import Usd

    stage = Usd.Stage.Open(str(shot))
    attr = stage.GetPrimAtPath(prim).GetAttribute("points")
    return np.stack([np.asarray(attr.Get(t), np.float64) for t in attr.GetTimeSamples()])


def triangle_health(rest: np.ndarray, frames: np.ndarray, triangles: np.ndarray, moving: np.ndarray) -> dict:
    """Flipped triangles and the largest edge stretch / squash over frames (triangles with a moving corner)."""
    tri = triangles[moving[triangles].any(axis=1)]

    def normals_edges(p):
        a, b, c = p[..., tri[:, 0], :], p[..., tri[:, 1], :], p[..., tri[:, 2], :]
        n = np.cross(b - a, c - a)
        return n, np.stack([np.linalg.norm(b - a, axis=-1), np.linalg.norm(c - b, axis=-1),
                            np.linalg.norm(a - c, axis=-1)], axis=-1)

    n0, e0 = normals_edges(rest)
    n1, e1 = normals_edges(frames)
    ratio = e1 / np.maximum(e0, 1e-12)
    return {"triangles": int(len(tri)), "flipped": int(((n1 * n0).sum(axis=-1) < 0).any(axis=0).sum()),
            "maxStretch": round(float(ratio.max()), 3), "maxSquash": round(float(1 / ratio.min()), 3)}


def off_face_mm(rest, frames, face_ids, scale_to_mm) -> float:
    off = np.ones(len(rest), bool)
    off[face_ids] = False
    return round(float(np.linalg.norm(frames[:, off] - rest[off], axis=-1).max() * scale_to_mm), 4)


def process(shot: Path, args) -> tuple[float, dict]:
    from difface_usd.pipeline import process_stage

    started = time.perf_counter()
    summary = process_stage(shot, attach=True, force=True, seed=args.seed, steps=args.steps, sampler=args.sampler)
    return time.perf_counter() - started, summary.timings


def make_shots(folder: Path, audio: Path) -> dict:
    from difface_usd.assets import default_head
    from difface_usd.characters import make
    from difface_usd.stage.binding import bind_prim
    from difface_usd.stage.character_asset import MESH, write_character_asset
    from difface_usd.stage.shot import write_head_asset, write_shot

    head = default_head()
    (folder / "default").mkdir()
    default_asset = write_head_asset(folder / "default" / "head.usda", head.points, head.faces, head.pivot)
    shots = {"default": {"shot": write_shot(folder / "default" / "shot.usda", default_asset, audio=str(audio),
                                            tcps=TCPS, duration=6.0), "prim": "/Shot/Head/Face"}}
    for kind in ("remeshed", "stylised"):
        (folder / kind).mkdir()
        character = make.KINDS[kind]()
        asset = write_character_asset(folder / kind / "asset.usda", character)
        started = time.perf_counter()
        binding, layer = bind_prim(asset, MESH)
        shots[kind] = {"shot": write_shot(folder / kind / "shot.usda", layer, audio=str(audio), tcps=TCPS,
                                          duration=6.0), "prim": "/Shot/Head/Geo", "binding": binding,
                       "bindSeconds": round(time.perf_counter() - started, 3), "points": len(character.points),
                       "triangles": character.faces, "mm": 1000.0 * character.meters_per_unit}
    return shots


def compare(shots: dict, phonemes, args) -> dict:
    from difface_usd.assets import default_head
    from difface_usd.characters.folds import FoldGuard
    from difface_usd.metrics import bilabial_closure_rate, lip_aperture, open_vowel_rate

    head = default_head()
    ref = shots["default"]["frames"]
    up, low = head.regions["lip_upper_mid"], head.regions["lip_lower_mid"]
    skin = np.zeros(len(head.points), bool)
    skin[head.regions["skin"]] = True
    report = {"default": {"closure": bilabial_closure_rate(ref, up, low, phonemes, TCPS),
                          "openVowels": open_vowel_rate(ref, up, low, phonemes, TCPS),
                          "processSeconds": round(shots["default"]["seconds"], 3),
                          **triangle_health(head.points, ref, head.faces[skin[head.faces].all(axis=1)], skin)}}
    for kind in ("remeshed", "stylised"):
        s, b = shots[kind], shots[kind]["binding"]
        frames, r = s["frames"], b.regions
        entry = {"points": s["points"], "bindSeconds": s["bindSeconds"], "processSeconds": round(s["seconds"], 3),
                 "closure": bilabial_closure_rate(frames, r["lip_upper_mid"], r["lip_lower_mid"], phonemes, TCPS),
                 "openVowels": open_vowel_rate(frames, r["lip_upper_mid"], r["lip_lower_mid"], phonemes, TCPS),
                 "offFaceMaxMm": off_face_mm(b.rest, frames, r["face"], s["mm"]),
                 **triangle_health(b.rest, frames, s["triangles"], b.weights > 0)}
        synth = np.broadcast_to(head.points, (len(ref), *head.points.shape)) + (ref - head.points)
        runs = []
        for _ in range(REPEATS):           # the median of a few: one run moves by tens of percent on this machine
            fresh = replace(b)                                                 # the operator built again, as in process
            started = time.perf_counter()
            carried = fresh.transfer(synth)                                    # blink repair included
            middle = time.perf_counter()
            FoldGuard.for_binding(fresh, s["triangles"]).apply(carried)
            runs.append((middle - started, time.perf_counter() - middle))
        entry["transferSeconds"], entry["guardSeconds"] = (round(float(np.median(r)), 3) for r in zip(*runs))
        spent = entry["transferSeconds"] + entry["guardSeconds"]
        entry["transferOverhead"] = round(spent / (s["seconds"] - spent), 4)  # both, against the rest of process
        if kind == "remeshed":
            mine = lip_aperture(frames, r["lip_upper_mid"], r["lip_lower_mid"])
            theirs = lip_aperture(ref, up, low)
            entry["apertureRmsMm"] = round(float(np.sqrt(np.mean((mine - theirs) ** 2))), 4)
            entry["apertureRmsMmRestRemoved"] = round(float(np.sqrt(np.mean(((mine - mine[0]) - (theirs - theirs[0])) ** 2))), 4)
            mapped = (frames[:, b.inverse_vertices] * b.inverse_weights[None, :, :, None]).sum(axis=2)
            lips = head.regions["lips"]
            entry["lipVertexMeanMm"] = round(float(np.linalg.norm(mapped[:, lips] - ref[:, lips], axis=-1).mean() * 1000), 4)
            entry["lipVertexMaxMm"] = round(float(np.linalg.norm(mapped[:, lips] - ref[:, lips], axis=-1).max() * 1000), 4)
        report[kind] = entry
    return report


def corpus_rates(shots: dict, args) -> dict:
    """Closure and open-vowel rates over ``args.clips`` corpus clips: default head vs characters."""
    from difface_usd.assets import default_head
    from difface_usd.characters.folds import FoldGuard
    from difface_usd.datasets import open_dataset
    from difface_usd.engine.api import load_models, synthesize
    from difface_usd.metrics import bilabial_closure_rate, open_vowel_rate

    head, models = default_head(), load_models(None)
    dataset = open_dataset(args.data, split=args.split)
    lips = {"default": (head.regions["lip_upper_mid"], head.regions["lip_lower_mid"], None)}
    for kind in ("remeshed", "stylised"):
        r = shots[kind]["binding"].regions
        lips[kind] = (r["lip_upper_mid"], r["lip_lower_mid"], shots[kind]["binding"])
    rates = {kind: {"closure": [], "openVowels": []} for kind in lips}
    worst = {kind: {"flipped": 0, "maxStretch": 0.0, "maxSquash": 0.0, "unguardedFlipped": 0, "guardedFrames": 0}
             for kind in ("remeshed", "stylised")}
    guards = {kind: FoldGuard.for_binding(shots[kind]["binding"], shots[kind]["triangles"]) for kind in worst}
    for i in range(min(args.clips, len(dataset))):
        clip = dataset[i]
        phonemes = clip.meta["phonemes"]
        face = synthesize((clip.audio, clip.sample_rate), model=models, seed=args.seed + i, parts=("face",)).face[0]
        for kind, (up, low, binding) in lips.items():
            frames = face
            if binding is not None:                  # as `difface process` does: transfer, then the fold guard
                carried = binding.transfer(face)
                guarded = guards[kind].apply(carried)
                frames, w = guarded.points, worst[kind]
                health = triangle_health(binding.rest, frames, shots[kind]["triangles"], binding.weights > 0)
                unguarded = triangle_health(binding.rest, carried, shots[kind]["triangles"], binding.weights > 0)
                worst[kind] = {"flipped": max(w["flipped"], health["flipped"]),
                               **{k: max(w[k], health[k]) for k in ("maxStretch", "maxSquash")},
                               "unguardedFlipped": max(w["unguardedFlipped"], unguarded["flipped"]),
                               "guardedFrames": w["guardedFrames"] + len(guarded.frames)}
            rates[kind]["closure"].append(bilabial_closure_rate(frames, up, low, phonemes, models.face.fps))
            rates[kind]["openVowels"].append(open_vowel_rate(frames, up, low, phonemes, models.face.fps))
    out = {kind: {k: round(float(np.nanmean(v)), 4) for k, v in r.items()} for kind, r in rates.items()}
    for kind, w in worst.items():           # the worst clip's triangle figures, and the frames guarded in all
        out[kind].update({f"worstClip{k[0].upper()}{k[1:]}": v for k, v in w.items() if k != "guardedFrames"})
        out[kind]["guardedFrames"] = w["guardedFrames"]
    return {"split": args.split, "clips": min(args.clips, len(dataset)), **out}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--sampler", default=None)
    parser.add_argument("--data", default=None, help="corpus folder: also score closures and open vowels over its clips")
    parser.add_argument("--split", default="unseen_voice")
    parser.add_argument("--clips", type=int, default=40)
    args = parser.parse_args()
    import difface_usd

    audio = Path(difface_usd.__file__).resolve().parent / "data" / "demo" / "line.wav"
    phonemes = json.loads(audio.with_suffix(".json").read_text())["phonemes"]
    with tempfile.TemporaryDirectory() as tmp:
        shots = make_shots(Path(tmp), audio)
        for name, s in shots.items():
            s["seconds"], s["timings"] = process(s["shot"], args)
            s["frames"] = composed_points(s["shot"], s["prim"])
        report = compare(shots, phonemes, args)
        if args.data:
            report["corpus"] = corpus_rates(shots, args)
    report["settings"] = {"seed": args.seed, "steps": args.steps, "sampler": args.sampler, "tcps": TCPS}
    print(json.dumps(report, indent=2, default=float))


if __name__ == "__main__":
    main()
