"""Ground-truth motion for one clip: face blendshape weights and head rotation, both at ``fps``."""
from __future__ import annotations

import numpy as np

from difface_usd.corpus import expression, prosody
from difface_usd.corpus.head_motion import head_rotation
from difface_usd.corpus.rig import frame_times, n_frames_for, speech_weights
from difface_usd.corpus.style import SpeakingStyle

FPS = 30.0


def clip_motion(phones, audio: np.ndarray, sample_rate: int, style: SpeakingStyle, seed,
                fps: float = FPS) -> tuple[np.ndarray, np.ndarray]:
    """(weights [F, 52] float32 in ARKIT_NAMES order, head [F, 3] float32 axis-angle radians)."""
    rng = np.random.default_rng(seed)
    n = n_frames_for(len(audio) / sample_rate, fps)
    t = frame_times(n, fps)
    weights = speech_weights(phones, n, fps, style, rng)
    loud = prosody.loudness_db(audio, sample_rate, n, fps)
    f0 = prosody.pitch_hz(audio, sample_rate, n, fps)
    voiced = (f0 > 0) & (loud > loud.max() - 35)
    loud_z = prosody.zscore(loud, loud > loud.max() - 35)
    pitch_z = prosody.zscore(np.log(np.maximum(f0, 1.0)), voiced) * voiced
    expression.add_blinks(weights, t, style, rng)
    expression.add_gaze(weights, t, rng)
    expression.add_brows(weights, t, pitch_z, loud_z, style=style, rng=rng)
    head = head_rotation(loud_z, pitch_z, voiced, fps=fps, style=style, rng=rng)
    return np.clip(weights, 0.0, 1.0).astype(np.float32), head
