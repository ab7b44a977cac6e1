"""Each metric on a case small enough to compute by hand."""
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from difface_usd import metrics as M

UPPER, LOWER = [0, 1], [2]


def mouth(apertures_mm):
    """[F, 4, 3] metres: vertices 0/1 straddle the upper lip (mean at the aperture), 2 is the lower
    lip at the origin, 3 is a non-lip vertex far away."""
    frames = []
    for a in apertures_mm:
        y = a / 1000.0
        frames.append([[0.0, y - 0.001, 0.0], [0.0, y + 0.001, 0.0], [0.0, 0.0, 0.0], [0.5, 0.5, 0.5]])
    return np.array(frames)


def test_lip_aperture_mm():
    np.testing.assert_allclose(M.lip_aperture(mouth([10.0, 0.0, 2.5]), UPPER, LOWER), [10.0, 0.0, 2.5], atol=1e-9)


def test_dtw_hand_cases():
    assert M.dtw_distance([0, 1, 2], [0, 0, 1, 2]) == 0.0          # a pure time warp costs nothing
    assert M.dtw_distance([0, 0, 0], [1, 1, 1]) == 3.0
    assert M.dtw_distance([0, 2], [1]) == 2.0                      # both samples must match the one
    assert M.dtw_distance([0, 3, 1], [0, 1]) == 2.0                # (0,0)+(1,1)+(2,1) = 0+2+0
    with pytest.raises(ValueError):
        M.dtw_distance([], [1])


def test_lip_sync_dtw():
    gt = mouth([10.0, 5.0, 0.0])
    assert M.lip_sync_dtw(gt, mouth([12.0, 7.0, 2.0]), UPPER, LOWER) == pytest.approx(2.0)   # 6 mm / 3 frames
    late = mouth([10.0, 10.0, 5.0, 0.0])
    assert M.lip_sync_dtw(gt, late, UPPER, LOWER) == pytest.approx(0.0, abs=1e-9)            # a lag is warped away


def test_lip_vertex_error_uses_true_l2_max_over_lips():
    gt = np.zeros((2, 4, 3))
    pred = gt.copy()
    pred[0, 0] = [0.003, 0.004, 0.0]     # 5 mm
    pred[0, 1] = [0.001, 0.0, 0.0]       # 1 mm
    pred[1, 2] = [0.0, 0.0, 0.002]       # 2 mm
    pred[:, 3] = 1.0                     # not a lip vertex: ignored
    assert M.lip_vertex_error(gt, pred, [0, 1, 2]) == pytest.approx(3.5)   # mean(5, 2)


def test_diversity_lips_and_head():
    base = np.zeros((3, 4, 3))
    samples = np.stack([base + [dx / 1000.0, 0, 0] for dx in (0.0, 1.0, 3.0)])
    assert M.lip_diversity(samples, [0, 1, 2]) == pytest.approx(2.0)        # pairs 1, 3, 2 mm
    yaw = lambda deg: np.tile(Rotation.from_euler("y", deg, degrees=True).as_rotvec(), (5, 1))  # noqa: E731
    heads = np.stack([yaw(0), yaw(10), yaw(30)])
    assert M.head_diversity(heads) == pytest.approx(20.0)                   # pairs 10, 30, 20 degrees
    with pytest.raises(ValueError):
        M.head_diversity(heads[:1])


def test_head_speed_and_motion_beats():
    steady = np.array([[0.0, 0.0, math.radians(i)] for i in range(10)])     # 1 degree per frame
    np.testing.assert_allclose(M.head_angular_speed(steady, 30.0), 30.0)
    t = np.arange(60)
    speed_deg = 1.0 - 0.9 * np.cos(2 * np.pi * (t - 10) / 20)                   # slowest at t = 10, 30, 50
    yaw = np.concatenate([[0.0], np.cumsum(speed_deg)])
    head = np.stack([np.zeros_like(yaw), np.radians(yaw), np.zeros_like(yaw)], axis=1)
    assert M.motion_beats(head, 30.0).tolist() == [11, 31, 51]


def test_beat_alignment_bailando():
    assert M.beat_alignment([10, 20], [10, 23]) == pytest.approx((1 + math.exp(-9 / 18)) / 2)
    assert M.beat_alignment([], [5]) == 0.0
    assert math.isnan(M.beat_alignment([5], []))


def test_audio_beats_find_clicks():
    sr = 16000
    rng = np.random.default_rng(0)
    x = 0.001 * rng.standard_normal(2 * sr)
    for t in (0.5, 1.0, 1.5):
        i = int(t * sr)
        x[i:i + 160] += 0.5 * np.hanning(160) * np.sin(np.arange(160) * 1.3)
    assert M.audio_beats(x, sr, 30.0).tolist() == [15, 30, 45]
    speed = 1.0 - 0.9 * np.cos(2 * np.pi * (np.arange(59) - 14) / 15)      # slowest 14->15, 29->30, 44->45
    head = np.zeros((60, 3))
    head[:, 1] = np.radians(np.concatenate([[0.0], np.cumsum(speed)]))
    assert M.head_beat_alignment(head, x, sr, 30.0) == pytest.approx(1.0)


def test_bilabial_closure_rate():
    fps = 30.0
    aperture = np.full(30, 10.0)
    aperture[9] = 1.0                                        # closed (< 20% of 10 mm) at 0.30 s
    verts = mouth(aperture)
    phonemes = [("p", 0.33, 0.38),     # closure 30 ms before the phoneme: within 60 ms -> hit
                ("M1", 0.70, 0.75),    # ARPAbet with stress digit, mouth open -> miss
                ("aa", 0.30, 0.40),    # not bilabial: ignored
                ("B", 0.05, 0.10)]     # open -> miss
    assert M.bilabial_closure_rate(verts, UPPER, LOWER, phonemes, fps) == pytest.approx(1 / 3)
    assert math.isnan(M.bilabial_closure_rate(verts, UPPER, LOWER, [("aa", 0.1, 0.2)], fps))


def test_open_vowel_rate():
    fps = 30.0
    aperture = np.full(30, 2.0)                              # span 2..12 mm: threshold 2 + 0.4 * 10 = 6 mm
    aperture[9] = 12.0                                       # wide open at 0.30 s
    aperture[20] = 5.0                                       # opens, but below 40% of the span
    verts = mouth(aperture)
    phonemes = [("aa", 0.33, 0.38),    # peak 30 ms before the vowel: within 60 ms -> hit
                ("AE1", 0.66, 0.68),   # stress digit stripped; 5 mm < 6 mm -> miss
                ("ah", 0.30, 0.40),    # schwa-like: not an open vowel, ignored
                ("p", 0.30, 0.40)]     # ignored
    assert M.open_vowel_rate(verts, UPPER, LOWER, phonemes, fps) == pytest.approx(1 / 2)
    assert math.isnan(M.open_vowel_rate(verts, UPPER, LOWER, [("p", 0.1, 0.2)], fps))


def test_head_statistics_and_window_means():
    fps = 30.0
    t = np.arange(120) / fps                                 # 4 s
    turn = np.radians(2.0 + 3.0 * t / 60.0)                  # 2 degrees, rising 3 degrees a minute
    head = np.stack([np.zeros_like(t), turn, np.radians(np.where(t < 2, -1.0, 1.0))], axis=1)
    stats = M.head_statistics(head, fps)
    assert stats["mean"][1] == pytest.approx(2.0 + 3.0 * t.mean() / 60.0)
    assert stats["drift_per_min"][1] == pytest.approx(3.0)
    assert stats["drift_per_min"][0] == pytest.approx(0.0)
    assert stats["std"][2] == pytest.approx(1.0) and stats["range"][2] == pytest.approx(2.0)
    means = M.window_means(head, fps, window_s=2.0)          # two whole windows
    np.testing.assert_allclose(means[:, 2], [-1.0, 1.0])
    assert M.window_means(head[:10], fps, window_s=2.0).shape == (1, 3)   # shorter than a window: one mean
