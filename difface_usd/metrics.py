"""Evaluation metrics (numpy/scipy only). Definitions, units and sources: docs/metrics.md.

Vertices are metres (``[F, V, 3]``), reported distances are millimetres; head poses are
axis-angle radians (``[F, 3]``), reported angles are degrees. Frames are model frames at ``fps``.
"""
from __future__ import annotations

from itertools import combinations
from typing import Iterable, Sequence

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.signal import argrelextrema, find_peaks, stft
from scipy.spatial.transform import Rotation

MM = 1000.0                       # metres -> millimetres
BEAT_SIGMA = 3.0                  # frames: smoothing of head speed and tolerance of beat alignment
BILABIALS = frozenset({"p", "b", "m"})
# Low (open-jaw) vowels of lower-case ARPAbet; "ah" is left out: unstressed it is the schwa,
# which barely opens the mouth, and the corpus' phone table has no stress marks to tell.
OPEN_VOWELS = frozenset({"aa", "ae", "ao", "aw", "ay"})


# ---------------------------------------------------------------------------------------------
# lips

def lip_aperture(vertices: np.ndarray, upper: Sequence[int], lower: Sequence[int]) -> np.ndarray:
    """Per-frame mouth opening in mm: distance between the mean of the ``upper`` inner-lip vertices
    and the mean of the ``lower`` ones (the head's ``lip_upper_mid`` / ``lip_lower_mid`` regions)."""
    v = np.asarray(vertices, dtype=np.float64)
    gap = v[:, list(upper)].mean(axis=1) - v[:, list(lower)].mean(axis=1)
    return np.linalg.norm(gap, axis=-1) * MM


def dtw_distance(a: np.ndarray, b: np.ndarray) -> float:
    """Dynamic time warping cost between 1-D curves with L1 local cost and the steps
    (1,0), (0,1), (1,1); total cost of the optimal path (not normalised)."""
    a, b = np.asarray(a, np.float64).ravel(), np.asarray(b, np.float64).ravel()
    n, m = len(a), len(b)
    if n == 0 or m == 0:
        raise ValueError("dtw_distance needs two non-empty curves")
    cost = np.abs(a[:, None] - b[None, :])
    acc = np.full((n + 1, m + 1), np.inf)
    acc[0, 0] = 0.0
    for k in range(2, n + m + 1):               # sweep anti-diagonals i + j = k: O(n + m) numpy steps
        i = np.arange(max(1, k - m), min(n, k - 1) + 1)
        j = k - i
        best = np.minimum(np.minimum(acc[i - 1, j], acc[i, j - 1]), acc[i - 1, j - 1])
        acc[i, j] = cost[i - 1, j - 1] + best
    return float(acc[n, m])


def lip_sync_dtw(gt: np.ndarray, pred: np.ndarray, upper: Sequence[int], lower: Sequence[int]) -> float:
    """Lip-Sync (mm): DTW (L1) between ground-truth and predicted lip-aperture curves divided by the
    number of ground-truth frames, as the 3DiFACE release's ``compute_dtw_w_lip_dist``."""
    gt_open = lip_aperture(gt, upper, lower)
    return dtw_distance(gt_open, lip_aperture(pred, upper, lower)) / len(gt_open)


def lip_vertex_error(gt: np.ndarray, pred: np.ndarray, lips: Sequence[int]) -> float:
    """LVE (mm): per frame the largest true L2 distance over the lip vertices, mean over frames
    (Imitator's ``lip_max_l2``; CodeTalker's LVE is the same with squared distances in m^2)."""
    gt, pred = np.asarray(gt, np.float64), np.asarray(pred, np.float64)
    if gt.shape != pred.shape:
        raise ValueError(f"lip_vertex_error: shapes differ, {gt.shape} vs {pred.shape}")
    err = np.linalg.norm(gt[:, list(lips)] - pred[:, list(lips)], axis=-1)     # [F, L]
    return float(err.max(axis=1).mean() * MM)


def bilabial_closure_rate(vertices: np.ndarray, upper: Sequence[int], lower: Sequence[int],
                          phonemes: Iterable[tuple[str, float, float]], fps: float,
                          tolerance_s: float = 0.06, ratio: float = 0.2) -> float:
    """Fraction of p/b/m phonemes ``(label, start_s, end_s)`` during which (widened by
    ``tolerance_s`` each side) the lip aperture falls below ``ratio`` x the clip's largest aperture.

    Labels are compared lower-cased with stress digits stripped (ARPAbet ``B``, ``M1`` and
    espeak ``b`` all count). Returns ``nan`` when the clip has no bilabial phoneme.
    """
    aperture = lip_aperture(vertices, upper, lower)
    threshold = ratio * aperture.max()
    return _phoneme_hit_rate(aperture, phonemes, labels=BILABIALS, fps=fps, tolerance_s=tolerance_s,
                             hit=lambda near: near.min() < threshold)


def open_vowel_rate(vertices: np.ndarray, upper: Sequence[int], lower: Sequence[int],
                    phonemes: Iterable[tuple[str, float, float]], fps: float,
                    tolerance_s: float = 0.06, ratio: float = 0.4) -> float:
    """Fraction of open vowels (``OPEN_VOWELS``) during which (widened by ``tolerance_s`` each
    side) the lip aperture rises to at least ``ratio`` of the clip's aperture span above its
    smallest aperture: the opening counterpart of :func:`bilabial_closure_rate`. ``nan`` when the
    clip has no open vowel."""
    aperture = lip_aperture(vertices, upper, lower)
    threshold = aperture.min() + ratio * (aperture.max() - aperture.min())
    return _phoneme_hit_rate(aperture, phonemes, labels=OPEN_VOWELS, fps=fps, tolerance_s=tolerance_s,
                             hit=lambda near: near.max() >= threshold)


def _phoneme_hit_rate(aperture: np.ndarray, phonemes, *, labels: frozenset, fps: float, tolerance_s: float,
                      hit) -> float:
    """Share of the phonemes with a label in ``labels`` (lower-cased, stress digits stripped) for
    which ``hit(apertures within the phoneme widened by tolerance_s)`` holds; nan when there are none."""
    times = np.arange(len(aperture)) / fps
    hits = total = 0
    for label, start, end in phonemes:
        if label.lower().rstrip("012") not in labels:
            continue
        total += 1
        near = (times >= start - tolerance_s) & (times <= end + tolerance_s)
        hits += bool(near.any() and hit(aperture[near]))
    return hits / total if total else float("nan")


# ---------------------------------------------------------------------------------------------
# diversity

def _mean_pairwise(samples: np.ndarray, distance) -> float:
    if len(samples) < 2:
        raise ValueError("diversity needs at least two samples for the same audio")
    return float(np.mean([distance(a, b) for a, b in combinations(samples, 2)]))


def lip_diversity(face_samples: np.ndarray, lips: Sequence[int]) -> float:
    """Div^L (mm): mean over sample pairs of the mean over frames and lip vertices of the L2 distance,
    for ``[K, F, V, 3]`` samples generated from the same audio."""
    lips_only = np.asarray(face_samples, np.float64)[:, :, list(lips)]
    return _mean_pairwise(lips_only, lambda a, b: np.linalg.norm(a - b, axis=-1).mean() * MM)


def rotation_angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Per-frame geodesic angle (degrees) between axis-angle rotations ``a`` and ``b`` ``[F, 3]``."""
    rel = Rotation.from_rotvec(np.asarray(a, np.float64)).inv() * Rotation.from_rotvec(np.asarray(b, np.float64))
    return np.degrees(rel.magnitude())


def head_diversity(head_samples: np.ndarray) -> float:
    """Div^H (degrees): mean over sample pairs of the mean per-frame geodesic angle between the two
    head rotations, for ``[K, F, 3]`` axis-angle samples generated from the same audio."""
    return _mean_pairwise(np.asarray(head_samples, np.float64), lambda a, b: rotation_angle_deg(a, b).mean())


# ---------------------------------------------------------------------------------------------
# head-rotation statistics

HEAD_AXES = ("nod", "turn", "tilt")   # axis-angle x, y, z (Y up)


def head_statistics(head: np.ndarray, fps: float) -> dict[str, list[float]]:
    """Per axis (x nod, y turn, z tilt; axis-angle components in degrees) of one ``[F, 3]`` track:
    ``mean``, ``std``, ``range`` (max - min) and ``drift_per_min``: the slope of a least-squares
    line through the track, in degrees per minute (0 for a track that holds its level)."""
    deg = np.degrees(np.asarray(head, np.float64))
    t_min = np.arange(len(deg)) / fps / 60.0
    slope = np.polyfit(t_min, deg, 1)[0] if len(deg) > 1 else np.zeros(3)
    return {"mean": deg.mean(0).tolist(), "std": deg.std(0).tolist(), "range": np.ptp(deg, 0).tolist(),
            "drift_per_min": np.asarray(slope).tolist()}


def window_means(head: np.ndarray, fps: float, window_s: float = 60.0) -> np.ndarray:
    """Mean rotation (degrees, per axis) of each whole ``window_s`` window of a long track, ``[W, 3]``;
    the per-minute means a long line must hold (a last partial window is left out unless it is the only one)."""
    deg = np.degrees(np.asarray(head, np.float64))
    size = max(1, int(round(window_s * fps)))
    whole = len(deg) // size
    if whole == 0:
        return deg.mean(0, keepdims=True)
    return deg[: whole * size].reshape(whole, size, 3).mean(1)


# ---------------------------------------------------------------------------------------------
# head-motion beats

def head_angular_speed(head: np.ndarray, fps: float) -> np.ndarray:
    """Angular speed (degrees/s) between consecutive frames, ``[F - 1]``."""
    head = np.asarray(head, np.float64)
    return rotation_angle_deg(head[:-1], head[1:]) * fps


def motion_beats(head: np.ndarray, fps: float, sigma: float = BEAT_SIGMA) -> np.ndarray:
    """Frames where the head pauses: local minima of the Gaussian-smoothed (``sigma`` frames) angular
    speed (Bailando's kinematic beats). Speed sample ``t`` spans frames t..t+1 and is assigned to t+1."""
    speed = gaussian_filter1d(head_angular_speed(head, fps), sigma)
    return argrelextrema(speed, np.less)[0] + 1


def onset_envelope(samples: np.ndarray, sample_rate: int, hop_s: float = 0.01,
                   window_s: float = 0.04) -> tuple[np.ndarray, float]:
    """Spectral-flux onset strength of mono audio and its rate (Hz): the sum over frequency of the
    positive frame-to-frame increase of the log-compressed STFT magnitude ``log(1 + 100 |X|)``."""
    hop = max(1, int(round(hop_s * sample_rate)))
    window = max(hop + 1, int(round(window_s * sample_rate)))
    _, _, spec = stft(np.asarray(samples, np.float64), fs=sample_rate, window="hann", nperseg=window,
                      noverlap=window - hop, boundary="even", padded=True)
    log_mag = np.log1p(100.0 * np.abs(spec))
    flux = np.maximum(0.0, np.diff(log_mag, axis=1)).sum(axis=0)
    return np.concatenate([[0.0], flux]), sample_rate / hop


def audio_beats(samples: np.ndarray, sample_rate: int, fps: float, min_gap_s: float = 0.2) -> np.ndarray:
    """Model frames of the audio's onset peaks: peaks of the onset envelope at least ``min_gap_s`` apart
    whose prominence is at least the envelope's standard deviation."""
    env, rate = onset_envelope(samples, sample_rate)
    peaks, _ = find_peaks(env, distance=max(1, int(round(min_gap_s * rate))), prominence=env.std())
    return np.unique(np.round(peaks / rate * fps).astype(int))


def beat_alignment(motion: np.ndarray, audio: np.ndarray, sigma: float = BEAT_SIGMA) -> float:
    """BA (0..1) as Bailando: the mean over audio beats ``b`` of ``exp(-min_m (m - b)^2 / (2 sigma^2))``,
    ``m`` the motion beats (frames). 0 when there are no motion beats; ``nan`` without audio beats."""
    motion, audio = np.asarray(motion, np.float64), np.asarray(audio, np.float64)
    if len(audio) == 0:
        return float("nan")
    if len(motion) == 0:
        return 0.0
    nearest = np.min((audio[:, None] - motion[None, :]) ** 2, axis=1)
    return float(np.mean(np.exp(-nearest / (2.0 * sigma ** 2))))


def head_beat_alignment(head: np.ndarray, samples: np.ndarray, sample_rate: int, fps: float,
                        sigma: float = BEAT_SIGMA) -> float:
    """BA between a head track and its audio (motion beats vs onset peaks, both in model frames)."""
    n = len(head)
    beats = audio_beats(samples, sample_rate, fps)
    return beat_alignment(motion_beats(head, fps, sigma), beats[beats < n], sigma)
