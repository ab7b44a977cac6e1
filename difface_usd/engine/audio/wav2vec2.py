"""wav2vec 2.0 (or any ``Wav2Vec2Model`` checkpoint) through ``transformers``, from a LOCAL folder.

FaceFormer / 3DiFACE style: the CNN features (50 Hz) are interpolated onto the model frames
*before* the transformer, so its output is one vector per model frame. Nothing is downloaded
(``local_files_only=True``); weights are not shipped with difface-usd.
Long clips run the transformer in overlapping windows (its attention is quadratic in length).
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np
import torch

from difface_usd.audio_io import resample
from difface_usd.engine.audio.features import crossfade, plan_windows, resample_to_frames
from difface_usd.errors import ModelError

SAMPLE_RATE = 16000
CNN_RATE = 50.0            # conv stack stride 320 samples
CNN_OFFSET_S = 200 / SAMPLE_RATE    # centre of the first 400-sample receptive field


@lru_cache(maxsize=2)
def _load_model(path: str):
    try:
        from transformers import Wav2Vec2Model
    except ImportError as exc:
        raise ModelError("the wav2vec2 encoder needs 'transformers' (pip install 'difface-usd[wav2vec]')") from exc
    try:
        model = Wav2Vec2Model.from_pretrained(path, local_files_only=True)
    except (OSError, ValueError) as exc:
        raise ModelError(f"{path}: cannot load a wav2vec2 model from this folder ({exc})") from exc
    return model.eval().requires_grad_(False).to(torch.float32)


class Wav2Vec2Encoder:
    name = "wav2vec2"

    def __init__(self, model_path: str, normalize: bool = True, window_s: float = 20.0, hop_s: float = 16.0):
        if not model_path or not Path(model_path).is_dir():
            raise ModelError(f"{model_path}: wav2vec2 model folder not found (give model_path=<local folder>)")
        if not 0 < hop_s < window_s:
            raise ValueError(f"need 0 < hop_s < window_s, got hop {hop_s}, window {window_s}")
        self.model_path = str(model_path)
        self.normalize, self.window_s, self.hop_s = bool(normalize), float(window_s), float(hop_s)

    @property
    def model(self):
        return _load_model(self.model_path)

    @property
    def feature_dim(self) -> int:
        return int(self.model.config.hidden_size)

    def encode(self, samples: np.ndarray, sample_rate: int, n_frames: int) -> torch.Tensor:
        x = resample(samples, sample_rate, SAMPLE_RATE).astype(np.float64)
        if self.normalize:   # what Wav2Vec2FeatureExtractor(do_normalize=True) does
            x = (x - x.mean()) / np.sqrt(x.var() + 1e-7)
        model = self.model
        with torch.inference_mode():
            cnn = model.feature_extractor(torch.from_numpy(x.astype(np.float32))[None])[0].T   # [T50, 512]
            cnn = resample_to_frames(cnn, CNN_RATE, len(samples) / sample_rate, n_frames, offset=CNN_OFFSET_S)
            fps = n_frames / (len(samples) / sample_rate)
            window = max(1, int(round(self.window_s * fps)))
            hop = max(1, int(round(self.hop_s * fps)))
            starts = plan_windows(n_frames, window, hop)
            chunks = []
            for s in starts:
                hidden, _ = model.feature_projection(cnn[None, s:s + window])
                chunks.append(model.encoder(hidden).last_hidden_state[0])
            return crossfade(chunks, starts, n_frames, max(1, (window - hop) // 2))

    def config(self) -> dict:
        return {"model_path": self.model_path, "normalize": self.normalize,
                "window_s": self.window_s, "hop_s": self.hop_s}
