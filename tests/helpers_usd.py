"""Shared pieces of the USD-side tests: a tiny trained model, real audio files, tiny shots.

The model is trained by the engine's own training code on the engine's fabricated clips (a
40-vertex mesh, log-mel features): seconds, and its template is the mesh our shots use.
"""
from __future__ import annotations

import contextlib
import hashlib
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

import difface_usd.stage  # noqa: F401  registers the schemas at collection, before any test touches the registry
from helpers_engine import make_clip, make_dataset, make_template

N_VERTICES = 40
_MODEL: dict[str, Path] = {}


def tiny_model_dir(root: Path) -> Path:
    """Train (once per test session) a face + head model: ddim, 5 steps by default."""
    if "dir" not in _MODEL:
        from difface_usd.engine.training import TrainConfig, train

        out = root / "tiny_model"
        clips = make_dataset(n_clips=6, n_vertices=N_VERTICES, seconds=2.0)
        for part in ("face", "head"):
            train(clips, out, TrainConfig(part=part, steps=60, batch_size=8, window=30, channels=[16, 32],
                                          encoder="logmel", diffusion_steps=50, sampler="ddim",
                                          sample_steps=5, val_every=10_000, save_every=10_000),
                  progress=False)
        _MODEL["dir"] = out
    return _MODEL["dir"]


def write_wav(path: Path, seconds: float = 2.0, index: int = 7, rate: int = 16000) -> Path:
    """A real WAV file of a voiced, syllable-shaped signal (the kind the tiny model learned)."""
    clip = make_clip(index, N_VERTICES, seconds)
    samples = clip.audio if rate == clip.sample_rate else np.interp(
        np.arange(int(seconds * rate)) / rate, np.arange(len(clip.audio)) / clip.sample_rate, clip.audio)
    sf.write(str(path), samples.astype(np.float32), rate, subtype="PCM_16")
    return path


def tiny_faces(n_vertices: int = N_VERTICES) -> np.ndarray:
    return np.array([[i, i + 1, i + 2] for i in range(n_vertices - 2)], dtype=np.int32)


def tiny_head(path: Path, n_vertices: int = N_VERTICES) -> Path:
    from difface_usd.stage.shot import write_head_asset

    return write_head_asset(path, make_template(n_vertices), tiny_faces(n_vertices), np.array([0.0, -0.05, 0.0]))


def tiny_shot(folder: Path, *, tcps: float = 24.0, start: float = 1.0, media_offset: float = 0.0,
              seconds: float = 2.0, audio: bool = True, samples: int = 1, n_vertices: int = N_VERTICES) -> Path:
    """``folder/shot.usda`` referencing ``folder/head.usda``, audio ``folder/line.wav``."""
    from difface_usd.stage.shot import write_shot

    folder.mkdir(parents=True, exist_ok=True)
    head = tiny_head(folder / "head.usda", n_vertices)
    wav = write_wav(folder / "line.wav", seconds) if audio else None
    return write_shot(folder / "shot.usda", head, audio=str(wav) if wav else None, tcps=tcps, start=start,
                      media_offset=media_offset, duration=seconds, samples=samples)


def digest_files(folder: Path) -> dict[str, str]:
    """sha256 of every file under ``folder`` (to prove sources are untouched, nothing left behind)."""
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@contextlib.contextmanager
def refused_writing_nothing(folder: Path, error: type[Exception], match: str):
    """The block raises ``error`` matching ``match`` and every file under ``folder`` stays as it was."""
    before = digest_files(folder)
    with pytest.raises(error, match=match):
        yield
    assert digest_files(folder) == before


def composed_points(stage_path: Path, prim: str = "/Shot/Head/Face") -> tuple[np.ndarray, np.ndarray]:
    """(times, points [N, V, 3]) of the composed animation."""
    from pxr import Usd

    stage = Usd.Stage.Open(str(stage_path))
    attr = stage.GetPrimAtPath(prim).GetAttribute("points")
    times = np.array(attr.GetTimeSamples())
    return times, np.stack([np.asarray(attr.Get(t)) for t in times]) if len(times) else np.zeros((0,))


def add_edit_layer(shot: Path, prim: str, name: str, ranges, keys: dict | None = None, tcps: float = 24.0) -> Path:
    """``shot``'s folder/NAME.usda with ``DiffaceEditAPI:NAME`` on ``prim`` (ranges, point keyframes
    ``{frame: points}``), sublayered at the top of ``shot``."""
    from pxr import Sdf

    path = Path(shot).parent / f"{name}.usda"
    layer = Sdf.Layer.CreateNew(str(path))
    layer.timeCodesPerSecond = layer.framesPerSecond = tcps
    face = Sdf.CreatePrimInLayer(layer, prim)
    face.SetInfo("apiSchemas", Sdf.TokenListOp.Create(prependedItems=[f"DiffaceEditAPI:{name}"]))
    if keys:
        spec = Sdf.AttributeSpec(face, f"difface:edit:{name}:points", Sdf.ValueTypeNames.Point3fArray)
        for frame, points in keys.items():
            layer.SetTimeSample(spec.path, float(frame), np.asarray(points, np.float32))
    spec = Sdf.AttributeSpec(face, f"difface:edit:{name}:ranges", Sdf.ValueTypeNames.Float2Array, Sdf.VariabilityUniform)
    spec.default = ranges
    layer.Save()
    root = Sdf.Layer.FindOrOpen(str(shot))
    root.subLayerPaths.insert(0, f"./{path.name}")
    root.Save()
    return path
