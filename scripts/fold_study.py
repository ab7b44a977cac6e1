"""Why the 110k-vertex benchmark head folded, what the crease blend leaves, and whether a
jaw-keyed repair would have fixed it.

Prints the figures of docs/characters.md (step 8, "Crease blend", and Limits): the triangles
that break the rule on the demo take (DDIM-10 and DDPM-500) without the fold guard, with the
binding's crease blend and without it (how far apart along the template surface the corners of
those are bound); and, without the blend on the DDPM-500 take, how much of the guard's own
per-frame change a change linear in the frame's ARKit weights explains (fitted in sample, least
squares) and how many frames that linear change would leave folded.

    .venv/bin/python scripts/fold_study.py        # ~4 min: binds the 110k head, guards 170 frames
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

SIZE = (0.6, 3)          # make.remeshed(reduction, subdivide): benchmarks/bench_bind.py's "100k"


def bound_apart_mm(binding, broken: np.ndarray) -> list[float]:
    """Largest template-surface (geodesic) distance between the bound triangles of each broken
    triangle's corners, mm: median and largest over the broken triangles."""
    faces, points = binding.template_faces, binding.template_points
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    length = np.linalg.norm(points[edges[:, 0]] - points[edges[:, 1]], axis=1)
    graph = sp.csr_matrix((np.r_[length, length], (np.r_[edges[:, 0], edges[:, 1]], np.r_[edges[:, 1], edges[:, 0]])),
                          shape=(len(points), len(points)))
    first = faces[binding.triangles[broken], 0]                                   # [B, 3] a corner of each bound triangle
    sources = np.unique(first[:, 0])
    distance = dijkstra(graph, indices=sources)
    rows = np.searchsorted(sources, first[:, 0])
    apart = np.maximum(distance[rows, first[:, 1]], distance[rows, first[:, 2]]) * 1000
    return [round(float(np.median(apart)), 2), round(float(apart.max()), 2)]


def keyed_fit(guard, carried: np.ndarray, face: np.ndarray) -> dict:
    from difface_usd.assets import ARKIT_INDEX, default_head

    guarded = guard.apply(carried)
    change = guarded.points.astype(np.float64) - carried
    moved = np.flatnonzero(np.abs(change).max(axis=(0, 2)) > 0)
    target = change[:, moved].reshape(len(face), -1)
    head = default_head()
    basis = head.basis().reshape(len(head.blendshapes), -1).astype(np.float64)
    weights = np.linalg.lstsq(basis.T, (face - head.points).reshape(len(face), -1).T, rcond=None)[0].T   # [N, 52]
    out = {"guardedFrames": len(guarded.frames), "unresolved": len(guarded.unresolved), "changedPoints": len(moved)}
    for name, columns in (("jawOpen", [ARKIT_INDEX["jawOpen"]]), ("all52", list(range(basis.shape[0])))):
        x = np.concatenate([weights[:, columns], np.ones((len(face), 1))], axis=1)
        predicted = x @ np.linalg.lstsq(x, target, rcond=None)[0]
        explained = 1 - ((target - predicted) ** 2).sum() / ((target - target.mean(axis=0)) ** 2).sum()
        keyed = carried.copy()
        keyed[:, moved] += predicted.reshape(len(face), len(moved), 3)
        out[name] = {"explained": round(float(explained), 3),
                     "framesLeftFolded": int(guard.health.breaking(keyed.astype(np.float32)).any(axis=1).sum())}
    return out


def breaking_figures(guard, carried: np.ndarray, *, binding=None) -> dict:
    """How many frames and triangles of ``carried`` break the rule, how far (and, given the
    ``binding``, how far apart its corners are bound)."""
    ratio, factor = guard.health.measure(carried)
    breaking = (ratio <= 0) | (factor > 3)
    broken = np.flatnonzero(breaking.any(axis=0))
    out = {"frames": len(carried), "framesBreaking": int(breaking.any(axis=1).sum()),
           "trianglesBreaking": len(broken), "maxEdgeFactor": round(float(factor.max()), 2),
           "minAreaRatio": round(float(ratio.min()), 2)}
    if binding is not None and len(broken):
        out["boundApartMedianMaxMm"] = bound_apart_mm(binding, guard.triangles[broken])
        out["edgeMedianMm"] = round(float(np.median(guard.health.length0[broken])) * 1000, 3)
    return out


def blend_moves(binding, without: np.ndarray, with_blend: np.ndarray) -> dict:
    """How far the blend moves points (mm, template scale): all, the lips region, and the lip
    aperture (upper minus lower lip midline, RMS over frames)."""
    mm = 1000.0 * binding.similarity.scale
    moved = np.linalg.norm(with_blend.astype(np.float64) - without, axis=-1) * mm
    upper, lower = binding.regions["lip_upper_mid"], binding.regions["lip_lower_mid"]
    aperture = [np.linalg.norm(f[:, upper].mean(axis=1) - f[:, lower].mean(axis=1), axis=-1) * mm
                for f in (without.astype(np.float64), with_blend.astype(np.float64))]
    return {"max": round(float(moved.max()), 3), "lipsMax": round(float(moved[:, binding.regions["lips"]].max()), 4),
            "apertureRms": round(float(np.sqrt(np.mean((aperture[1] - aperture[0]) ** 2))), 4)}


def main() -> None:
    from dataclasses import replace

    from difface_usd.characters import CharacterMesh, bind, make
    from difface_usd.characters.binding import torn_points
    from difface_usd.characters.folds import FoldGuard
    from difface_usd.engine.api import synthesize
    from difface_usd.shipped import DATA_DIR

    line = str(DATA_DIR / "demo" / "line.wav")
    character = make.remeshed(reduction=SIZE[0], subdivide=SIZE[1])
    mesh = CharacterMesh.from_polygons(character.name, character.points, np.full(len(character.faces), 3),
                                       character.faces.ravel())
    blended = bind(mesh)
    plain = replace(blended, crease_blend=None)          # the binding as it was before the crease blend
    guard = FoldGuard.for_binding(plain, mesh.triangles)
    quick = synthesize(line, sampler="ddim", steps=10).face[0]
    face = synthesize(line, seed=0).face[0].astype(np.float64)
    report = {"vertices": mesh.n_vertices, "tornPoints": len(torn_points(plain, mesh.triangles)),
              "creaseBlendVertices": len(blended.crease_blend.vertices) if blended.crease_blend else 0}
    for take, frames in (("ddim10", quick), ("ddpm500", face)):
        without, with_blend = plain.transfer(frames), blended.transfer(frames)
        report[take] = {"withoutBlend": breaking_figures(guard, without, binding=plain),
                        "withBlend": breaking_figures(guard, with_blend), "blendMovesMm": blend_moves(blended, without, with_blend)}
    report["ddpm500"]["withoutBlend"]["keyedRepair"] = keyed_fit(guard, plain.transfer(face), face)
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
