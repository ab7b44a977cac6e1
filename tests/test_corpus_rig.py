"""The procedural speech rig: closures, lip-teeth contact, rounding, styles, head motion."""
import numpy as np
import pytest

from difface_usd.assets import ARKIT_INDEX, ARKIT_NAMES, default_head
from difface_usd.corpus.motion import FPS, clip_motion
from difface_usd.corpus.phonemes import ARPABET, from_arpabet, from_espeak
from difface_usd.corpus.rig import speech_weights
from difface_usd.corpus.style import SpeakingStyle
from difface_usd.corpus.visemes import VISEMES
from difface_usd.metrics import bilabial_closure_rate, lip_aperture


def _timeline(labels_and_durations):
    phones, t = [], 0.0
    for label, dur in labels_and_durations:
        phones.append((label, t, t + dur))
        t += dur
    return phones, t


# short bilabials between wide-open vowels: the case that plain averaging smooths away
FAST = [("sil", 0.2), ("aa", 0.14), ("b", 0.04), ("aa", 0.12), ("m", 0.05), ("ae", 0.1), ("p", 0.045),
        ("aw", 0.15), ("p", 0.06), ("m", 0.05), ("iy", 0.12), ("b", 0.035), ("ow", 0.16), ("sil", 0.25)]


def _styles(n=12):
    return [SpeakingStyle()] + [SpeakingStyle.sample(np.random.default_rng(k)) for k in range(n - 1)]


def _audio(duration):
    rng = np.random.default_rng(3)
    t = np.arange(int(duration * 16000)) / 16000
    return (0.1 * np.sin(2 * np.pi * 140 * t) * (1 + np.sin(2 * np.pi * 3 * t)) + 0.001 * rng.normal(size=len(t))
            ).astype(np.float32)


@pytest.mark.parametrize("style", _styles(), ids=lambda s: f"amp{s.amplitude:.2f}")
def test_lips_close_on_every_bilabial_inside_the_phone(style):
    head = default_head()
    phones, duration = _timeline(FAST)
    weights = speech_weights(phones, int(round(duration * FPS)), FPS, style, np.random.default_rng(0))
    verts = head.pose(weights)
    upper, lower = head.regions["lip_upper_mid"], head.regions["lip_lower_mid"]
    # strict: no tolerance window, aperture below 20% of the clip's largest
    assert bilabial_closure_rate(verts, upper, lower, phones, FPS, tolerance_s=0.0) == 1.0
    aperture = lip_aperture(verts, upper, lower)
    assert aperture.max() > 8.0                        # mm: the vowels do open the mouth
    t = np.arange(len(aperture)) / FPS
    for label, start, end in phones:
        if label in "pbm":
            near = (t >= start - 0.5 / FPS) & (t <= end + 0.5 / FPS)
            assert aperture[near].min() < 1.5          # mm: lips in contact, not merely nearer


def test_articulation_targets_show_up():
    style = SpeakingStyle(target_jitter=0.0)
    w_of = lambda label: speech_weights([("sil", 0, 0.3), (label, 0.3, 0.5), ("sil", 0.5, 0.8)], 24, FPS, style,
                                        np.random.default_rng(0))[12]
    aa, iy, uw, f, th, w, l = (w_of(p) for p in ("aa", "iy", "uw", "f", "th", "w", "l"))
    jaw, pucker = ARKIT_INDEX["jawOpen"], ARKIT_INDEX["mouthPucker"]
    assert aa[jaw] > 2 * iy[jaw] and aa[jaw] > 0.3
    assert uw[pucker] > 0.4 and w[pucker] > 0.5 and aa[pucker] < 0.1
    assert f[ARKIT_INDEX["mouthRollLower"]] > 0.3 and f[ARKIT_INDEX["mouthUpperUpLeft"]] > 0.1
    assert th[ARKIT_INDEX["tongueOut"]] > 0.2 and l[ARKIT_INDEX["tongueOut"]] > 0.05
    assert iy[ARKIT_INDEX["mouthStretchLeft"]] > 0.2


def test_styles_make_one_sentence_many_motions_and_seeds_repeat():
    phones, duration = _timeline(FAST)
    audio = _audio(duration)
    a, b = (SpeakingStyle.sample(np.random.default_rng(k)) for k in (1, 2))
    wa, ha = clip_motion(phones, audio, 16000, a, seed=5)
    wa2, ha2 = clip_motion(phones, audio, 16000, a, seed=5)
    wb, hb = clip_motion(phones, audio, 16000, b, seed=5)
    wc, hc = clip_motion(phones, audio, 16000, a, seed=6)
    assert wa.tobytes() == wa2.tobytes() and ha.tobytes() == ha2.tobytes()
    assert np.abs(wa - wb).mean() > 0.01 and np.abs(ha - hb).mean() > 1e-3
    assert np.abs(wa - wc).max() > 0.05                # per-clip variation within one actor
    assert wa.dtype == np.float32 and wa.shape == (int(round(duration * FPS)), len(ARKIT_NAMES))
    assert 0.0 <= wa.min() and wa.max() <= 1.0


def test_head_motion_is_small_smooth_and_alive():
    phones, duration = _timeline(FAST * 3)
    _, head = clip_motion(phones, _audio(duration), 16000, SpeakingStyle(), seed=1)
    assert head.shape == (int(round(duration * FPS)), 3) and head.dtype == np.float32
    degrees = np.degrees(np.linalg.norm(head, axis=1))
    assert degrees.max() < 20 and head.std(axis=0).min() > np.radians(0.2)
    step = np.degrees(np.linalg.norm(np.diff(head, axis=0), axis=1))
    assert step.max() < 2.0                            # no jumps between frames at 30 fps


def test_blinks_happen_at_the_actor_rate():
    phones, duration = _timeline([("sil", 30.0)])
    for rate in (8.0, 26.0):
        w, _ = clip_motion(phones, _audio(duration), 16000, SpeakingStyle(blink_per_min=rate), seed=2)
        closed = w[:, ARKIT_INDEX["eyeBlinkLeft"]] > 0.8
        blinks = int(np.sum(closed[1:] & ~closed[:-1]))
        assert 0.4 * rate / 2 <= blinks <= 2.0 * rate / 2 + 2


def test_every_engine_phone_set_maps_to_the_viseme_table():
    assert set(VISEMES) == set(ARPABET)
    for label in ("pau", "HH", "AH0", "ax", "axr", "dx", "B", "m"):
        assert from_arpabet(label) in VISEMES
    for mnemonic in ("h", "@", "l", "oU", "w", "3:", "d", "_:", "aI@", "tS", "dZ", "T", "D", "N", "0", "V"):
        assert from_espeak(mnemonic) in VISEMES
    assert from_arpabet("xyz") is None and from_espeak("Q9") is None
