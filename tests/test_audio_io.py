"""audio_io: real decoding of files written with libsndfile, mono mix-down, resampling, validation."""
import numpy as np
import pytest
import soundfile as sf

from difface_usd.audio_io import audio_sha256, check_audio, load_audio, n_model_frames, resample, rms_dbfs
from difface_usd.errors import AudioError


def tone(sr, seconds=1.0, freq=440.0, amp=0.3):
    t = np.arange(int(sr * seconds)) / sr
    return (amp * np.sin(2 * np.pi * freq * t)).astype(np.float32)


@pytest.mark.parametrize("sr,fmt,subtype", [(16000, "WAV", "PCM_16"), (44100, "FLAC", "PCM_24"),
                                            (8000, "WAV", "FLOAT"), (48000, "OGG", "VORBIS")])
def test_load_any_rate_and_format(tmp_path, sr, fmt, subtype):
    x = tone(sr)
    path = tmp_path / f"clip.{fmt.lower()}"
    sf.write(path, x, sr, format=fmt, subtype=subtype)
    y, got_sr = load_audio(path)
    assert got_sr == sr and y.dtype == np.float32 and y.ndim == 1
    tol = 0.05 if fmt == "OGG" else 1e-4            # vorbis is lossy
    assert abs(len(y) - len(x)) <= (2048 if fmt == "OGG" else 0)
    n = min(len(x), len(y))
    assert np.abs(y[:n] - x[:n]).max() < tol


def test_stereo_is_mixed_down(tmp_path):
    left, right = tone(22050, freq=300), tone(22050, freq=700, amp=0.1)
    sf.write(tmp_path / "st.wav", np.stack([left, right], 1), 22050, subtype="FLOAT")
    y, _ = load_audio(tmp_path / "st.wav")
    np.testing.assert_allclose(y, (left + right) / 2, atol=1e-7)


def test_bad_files_name_the_path(tmp_path):
    missing = tmp_path / "nope.wav"
    with pytest.raises(AudioError, match="nope.wav.*not found"):
        load_audio(missing)
    garbage = tmp_path / "garbage.wav"
    garbage.write_bytes(b"RIFF\x00\x00not really a wave file" * 10)
    with pytest.raises(AudioError, match="garbage.wav.*cannot decode"):
        load_audio(garbage)
    empty = tmp_path / "empty.wav"
    sf.write(empty, np.zeros(0, np.float32), 16000)
    with pytest.raises(AudioError, match="empty.wav.*too short"):
        load_audio(empty)
    short = tmp_path / "short.wav"
    sf.write(short, tone(16000, 0.05), 16000)
    with pytest.raises(AudioError, match="short.wav.*too short"):
        load_audio(short)


def test_silence_is_rejected(tmp_path):
    sf.write(tmp_path / "zero.wav", np.zeros(16000, np.float32), 16000)
    with pytest.raises(AudioError, match="zero.wav.*digital silence"):
        load_audio(tmp_path / "zero.wav")
    rng = np.random.default_rng(0)
    quiet = rng.standard_normal(16000).astype(np.float32) * 10 ** (-70 / 20)    # RMS -70 dBFS
    sf.write(tmp_path / "hiss.wav", quiet, 16000, subtype="FLOAT")
    with pytest.raises(AudioError, match="hiss.wav.*silent.*-70"):
        load_audio(tmp_path / "hiss.wav")
    audible = quiet * 10 ** (20 / 20)                                             # -50 dBFS passes
    sf.write(tmp_path / "soft.wav", audible, 16000, subtype="FLOAT")
    assert load_audio(tmp_path / "soft.wav")[1] == 16000


def test_check_audio_arrays():
    with pytest.raises(AudioError, match="my clip.*NaN"):
        check_audio(np.full(16000, np.nan, np.float32), 16000, "my clip")
    with pytest.raises(AudioError, match="sample rate"):
        check_audio(tone(16000), 0)
    pcm = (tone(16000) * 32768).astype(np.int16)
    np.testing.assert_allclose(check_audio(pcm, 16000), tone(16000), atol=1 / 32768)
    assert rms_dbfs(np.ones(10)) == pytest.approx(0.0)
    assert rms_dbfs(np.zeros(10)) == float("-inf")


def test_resample_preserves_the_signal_and_is_deterministic():
    x = tone(48000, 1.0, freq=440.0)
    y = resample(x, 48000, 16000)
    assert y.dtype == np.float32 and len(y) == 16000
    ref = tone(16000, 1.0, freq=440.0)
    assert np.abs(y[200:-200] - ref[200:-200]).max() < 1e-3     # away from the filter's edge effects
    assert np.array_equal(y, resample(x, 48000, 16000))
    assert len(resample(tone(44100), 44100, 16000)) == 16000
    same = resample(x, 48000, 48000)
    assert np.array_equal(same, x) and same is not x


def test_hash_and_frame_count():
    x = tone(16000)
    assert audio_sha256(x, 16000) == audio_sha256(x.copy(), 16000)
    assert audio_sha256(x, 16000) != audio_sha256(x, 22050)
    y = x.copy(); y[5] += 1e-6
    assert audio_sha256(x, 16000) != audio_sha256(y, 16000)
    assert n_model_frames(16000 * 3 + 100, 16000, 30) == 90
    assert n_model_frames(int(16000 * 1.0167), 16000, 30) == 31


def test_audio_side_imports_neither_torch_nor_pxr():
    import subprocess
    import sys

    code = ("import difface_usd.audio_io, difface_usd.metrics, difface_usd.datasets, difface_usd.evaluation, "
            "difface_usd.datasets.vocaset, difface_usd.datasets.hdtf, sys; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('torch', 'pxr')))")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout
    assert out.strip() == "[]"
