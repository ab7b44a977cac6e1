"""A small fabricated motion dataset with a real, learnable audio -> motion relation.

Each clip is a voiced tone whose loudness follows a random syllable envelope; the "jaw" opens
with the envelope (face) and the head nods with a smoothed copy of it plus a slow random sway.
A model that listens can predict the mouth; one that does not, cannot.
"""
from __future__ import annotations

import numpy as np

from difface_usd.datasets.base import Clip

SR = 16000
FPS = 30.0


def envelope(rng: np.random.Generator, n_samples: int) -> np.ndarray:
    """Syllable-like loudness in [0, 1]: smooth bumps about 4 per second, with silent gaps."""
    t = np.arange(n_samples) / SR
    env = np.zeros(n_samples)
    centre = rng.uniform(0.05, 0.2)
    while centre < t[-1]:
        width = rng.uniform(0.05, 0.1)
        env += rng.uniform(0.6, 1.0) * np.exp(-0.5 * ((t - centre) / width) ** 2)
        centre += rng.uniform(0.18, 0.35)
    return np.clip(env, 0.0, 1.0)


def make_template(n_vertices: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return (rng.normal(size=(n_vertices, 3)) * 0.05).astype(np.float32)


def make_clip(index: int, n_vertices: int = 40, seconds: float = 3.0, subject: str = "s0",
              template: np.ndarray | None = None) -> Clip:
    rng = np.random.default_rng(1000 + index)
    n = int(seconds * SR)
    env = envelope(rng, n)
    t = np.arange(n) / SR
    f0 = rng.uniform(110, 220)
    audio = (0.5 * env * np.sin(2 * np.pi * f0 * t) * (1 + 0.3 * np.sin(2 * np.pi * 3 * f0 * t))
             + 1e-3 * rng.normal(size=n)).astype(np.float32)
    n_frames = int(round(seconds * FPS))
    frame_env = np.interp(np.arange(n_frames) / FPS, t, env)
    template = make_template(n_vertices) if template is None else template
    jaw = np.zeros((n_vertices, 3), np.float32)
    jaw[: n_vertices // 2, 1] = -0.01          # lower half of the "mouth" drops 1 cm when open
    jaw[: n_vertices // 4, 2] = 0.004
    vertices = template[None] + frame_env[:, None, None].astype(np.float32) * jaw[None]
    lag = np.convolve(frame_env, np.ones(9) / 9, mode="same")
    sway = 0.05 * np.sin(2 * np.pi * rng.uniform(0.1, 0.3) * np.arange(n_frames) / FPS + rng.uniform(0, 6.3))
    head = np.stack([0.15 * lag + sway, 0.5 * sway, 0.02 * lag], axis=1).astype(np.float32)
    return Clip(id=f"clip{index:03d}", subject=subject, fps=FPS, audio=audio, sample_rate=SR,
                vertices=vertices.astype(np.float32), template=template, head=head)


def make_dataset(n_clips: int = 8, n_vertices: int = 40, seconds: float = 3.0,
                 template: np.ndarray | None = None) -> list[Clip]:
    template = make_template(n_vertices) if template is None else template
    return [make_clip(i, n_vertices, seconds, subject=f"s{i % 2}", template=template) for i in range(n_clips)]


def random_face_model(n_vertices: int = 20, feature_dim: int = 80, seed: int = 0, **kw):
    """An untrained face denoiser with a non-zero decoder (so outputs depend on every input)."""
    import torch

    from difface_usd.engine.models import FaceDenoiser

    torch.manual_seed(seed)
    m = FaceDenoiser(n_vertices, feature_dim, channels=(32, 32, 32), **kw)
    torch.nn.init.normal_(m.decoder.weight, std=0.05)
    return m.eval()


_TRAINED: dict[str, str] = {}


def trained_models() -> str:
    """Folder with face.* and head.* trained briefly (once per test process) on the fabricated set."""
    import tempfile

    from difface_usd.engine.training import TrainConfig, train

    if "dir" not in _TRAINED:
        out = tempfile.mkdtemp(prefix="difface-engine-models-")
        clips = make_dataset(16, seconds=3.0)
        common = dict(encoder="logmel", sampler="ddim", sample_steps=25, val_every=100)
        train(clips, out, TrainConfig("face", steps=300, batch_size=16, channels=[32, 32, 32], **common),
              progress=False)
        train(clips, out, TrainConfig("head", steps=1500, batch_size=8, window=64, lr=1e-3,
                                      channels=[32, 32, 32], **common), progress=False)
        _TRAINED["dir"] = out
    return _TRAINED["dir"]
