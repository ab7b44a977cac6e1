"""Audio encoders: registry, time alignment, caching, Whisper parity with CTranslate2, wav2vec2 path."""
import numpy as np
import pytest
import torch

from helpers_audio import babble

from difface_usd.engine.audio import available_encoders, clear_memory_cache, encode_clip, get_encoder
from difface_usd.engine.audio.base import AudioEncoder
from difface_usd.engine.audio.features import (crossfade, mel_filterbank, plan_windows, resample_to_frames,
                                               whisper_log_mel)


def test_registry():
    assert {"whisper-tiny.en", "wav2vec2", "logmel"} <= set(available_encoders())
    with pytest.raises(ValueError, match="unknown audio encoder 'nope'"):
        get_encoder("nope")
    assert isinstance(get_encoder("logmel"), AudioEncoder)


def test_mel_filterbank_matches_transformers_whisper():
    audio_utils = pytest.importorskip("transformers.audio_utils")
    ref = audio_utils.mel_filter_bank(num_frequency_bins=201, num_mel_filters=80, min_frequency=0.0,
                                      max_frequency=8000.0, sampling_rate=16000, norm="slaney", mel_scale="slaney")
    np.testing.assert_allclose(mel_filterbank(), ref.T, rtol=1e-6, atol=1e-9)


def test_resample_to_frames_is_linear_in_time():
    feats = torch.arange(100, dtype=torch.float32)[:, None] * torch.tensor([1.0, -2.0])  # value = time * 50
    out = resample_to_frames(feats, 50.0, 2.0, 60)                  # 2 s at 30 fps
    expected = torch.arange(60, dtype=torch.float32) * (2.0 / 60) * 50
    torch.testing.assert_close(out[:, 0], expected)
    torch.testing.assert_close(out[:, 1], -2 * expected)
    late = resample_to_frames(feats, 50.0, 2.0, 60, offset=0.1)     # features 0.1 s late -> earlier index
    torch.testing.assert_close(late[10:, 0], expected[10:] - 5.0)
    assert torch.all(late[:3, 0] == 0)                              # clamped, no extrapolation


def test_crossfade_is_a_seamless_blend():
    starts = plan_windows(1000, 300, 250)
    assert starts == [0, 250, 500, 700] and all(s + 300 <= 1000 for s in starts)
    chunks = [torch.full((300, 1), float(k)) for k in range(len(starts))]
    out = crossfade(chunks, starts, 1000, fade=25)[:, 0]
    assert out[0] == 0 and out[-1] == 3
    steps = out.diff()
    assert torch.all(steps >= 0) and steps.max() <= 1 / 25 + 1e-6   # monotone ramps, no jumps
    assert plan_windows(100, 300, 250) == [0]


def test_logmel_alignment_shape_determinism():
    sr, enc = 22050, get_encoder("logmel")
    x = np.zeros(sr * 2, np.float32)
    x[sr:] = 0.3 * np.sin(2 * np.pi * 500 * np.arange(sr) / sr)     # tone switches on at exactly 1.0 s
    f = enc.encode(x, sr, 60)
    assert f.shape == (60, 80) and f.dtype == torch.float32
    energy = f.max(1).values
    assert torch.all(energy[:30] == energy[0])                        # frame 29 = 0.967 s: still silent
    assert energy[30] > energy[0] + 1.5 and torch.all(energy[31:] == energy[31])   # frame 30 = 1.0 s: on
    assert torch.equal(f, enc.encode(x, sr, 60))


def test_encode_clip_memory_and_disk_cache(tmp_path):
    clear_memory_cache()
    enc, x = get_encoder("logmel"), babble(16000, 1.5)
    a = encode_clip(enc, x, 16000, 45, cache_dir=tmp_path)
    assert encode_clip(enc, x, 16000, 45, cache_dir=tmp_path) is a           # memory hit
    files = list((tmp_path / "audio_features").glob("*.safetensors"))
    assert len(files) == 1 and not list((tmp_path / "audio_features").glob(".*tmp"))
    clear_memory_cache()
    b = encode_clip(enc, x, 16000, 45, cache_dir=tmp_path)                   # disk hit
    assert b is not a and torch.equal(a, b)
    files[0].write_bytes(b"damaged")                                         # damaged entry: recomputed
    clear_memory_cache()
    assert torch.equal(encode_clip(enc, x, 16000, 45, cache_dir=tmp_path), a)
    assert encode_clip(enc, x, 16000, 44, cache_dir=tmp_path).shape == (44, 80)   # n_frames is in the key
    import difface_usd.engine.audio as audio_pkg

    clear_memory_cache()
    budget = audio_pkg.MEMORY_CACHE_BYTES
    try:
        audio_pkg.MEMORY_CACHE_BYTES = 2 * a.nbytes            # room for two clips of this size
        first = encode_clip(enc, x, 16000, 45)
        encode_clip(enc, x * 0.5, 16000, 45)
        assert encode_clip(enc, x, 16000, 45) is first          # still cached, now most recent
        encode_clip(enc, x * 0.25, 16000, 45)                    # evicts the x * 0.5 entry, not x
        assert encode_clip(enc, x, 16000, 45) is first
        assert len(audio_pkg._memory) == 2
    finally:
        audio_pkg.MEMORY_CACHE_BYTES = budget
    clear_memory_cache()
    unwritable = tmp_path / "file-not-dir"
    unwritable.write_text("x")
    assert torch.equal(encode_clip(enc, x, 16000, 45, cache_dir=unwritable), a)  # cache failure is harmless


@pytest.fixture(scope="module")
def whisper():
    return get_encoder("whisper-tiny.en")


def test_whisper_matches_ctranslate2(whisper):
    ct2 = pytest.importorskip("ctranslate2")
    from difface_usd.audio_io import resample
    from difface_usd.engine.audio.whisper import default_model_path

    x16 = resample(babble(22050, 4.0), 22050, 16000)
    mel = whisper_log_mel(x16, pad_to=480000)[None]
    model = ct2.models.Whisper(str(default_model_path().parent), device="cpu", compute_type="float32",
                               intra_threads=2)
    ref = np.array(model.encode(ct2.StorageView.from_array(np.ascontiguousarray(mel))))
    with torch.inference_mode():
        ours = whisper.network(torch.from_numpy(mel)).numpy()
    assert ours.shape == ref.shape == (1, 1500, 384)
    assert np.abs(ours - ref).max() < 1e-3          # measured 2.7e-4 here, features span about +-12
    assert np.corrcoef(ours.ravel(), ref.ravel())[0, 1] > 0.999999


def test_whisper_encode_shape_and_determinism(whisper):
    x = babble(44100, 3.0, seed=1)
    stereo_mono = x                                  # any rate: 44.1 kHz in, resampled inside
    f = whisper.encode(stereo_mono, 44100, 90)
    assert f.shape == (90, 384) and f.dtype == torch.float32 and torch.isfinite(f).all()
    assert torch.equal(f, whisper.encode(x, 44100, 90))
    assert whisper.config() == {"window_s": 30.0, "hop_s": 25.0}


def test_whisper_long_audio_windows_without_seam(whisper):
    sr = 16000
    x = babble(sr, 62.0, seed=2)                     # three windows: 0-30 s, 25-55 s, 32-62 s
    full = whisper.features_50hz(x, sr)
    assert full.shape == (3100, 384)
    mel = torch.from_numpy(whisper_log_mel(x))
    with torch.inference_mode():
        first = whisper.network(mel[None, :, :3000])[0]
    torch.testing.assert_close(full[:1250], first[:1250], atol=1e-5, rtol=0)  # before the first fade
    odd = x[: int(61.37 * sr)]                       # odd number of mel frames: the last window must stay on grid
    tail = whisper.features_50hz(odd, sr)
    mel_odd = torch.from_numpy(whisper_log_mel(odd, pad_to=6138 * 160))
    assert tail.shape[0] == 3069
    with torch.inference_mode():
        last = whisper.network(mel_odd[None, :, 6138 - 3000:])[0]   # even start: mel 3138 = feature 1569
    torch.testing.assert_close(tail[-300:], last[-300:], atol=1e-5, rtol=0)   # after the last overlap
    steps = full.diff(dim=0).norm(dim=1)
    inside, seam = steps[100:1200].max(), steps[1250:1500].max()
    assert seam <= inside * 1.05                      # the cross-fade adds no jump beyond normal motion


def test_wav2vec2_from_local_folder(tmp_path):
    transformers = pytest.importorskip("transformers")
    torch.manual_seed(0)
    cfg = transformers.Wav2Vec2Config(hidden_size=32, num_hidden_layers=2, num_attention_heads=2,
                                      intermediate_size=64, conv_dim=(16, 16, 16, 16, 16, 16, 16),
                                      num_conv_pos_embeddings=16, num_conv_pos_embedding_groups=4)
    transformers.Wav2Vec2Model(cfg).save_pretrained(tmp_path / "w2v")
    enc = get_encoder("wav2vec2", model_path=str(tmp_path / "w2v"), window_s=1.0, hop_s=0.8)
    assert enc.feature_dim == 32
    x = babble(22050, 2.5, seed=3)
    f = enc.encode(x, 22050, 75)
    assert f.shape == (75, 32) and torch.isfinite(f).all()
    assert torch.equal(f, enc.encode(x, 22050, 75))
    assert enc.config()["model_path"] == str(tmp_path / "w2v")
    from difface_usd.errors import ModelError
    with pytest.raises(ModelError, match="missing-folder"):
        get_encoder("wav2vec2", model_path=str(tmp_path / "missing-folder"))


def test_whisper_speech_windows_pad_like_short_clips(whisper):
    """speech_s: each window holds that much audio and is zero-padded to 30 s, as a short clip is;
    audio no longer than speech_s is encoded exactly as before."""
    padded = get_encoder("whisper-tiny.en", window_s=30.0, hop_s=10.0, speech_s=12.0)
    assert padded.config() == {"window_s": 30.0, "hop_s": 10.0, "speech_s": 12.0}
    sr = 16000
    short = babble(sr, 8.0, seed=3)
    assert torch.equal(padded.features_50hz(short, sr), whisper.features_50hz(short, sr))
    x = babble(sr, 25.0, seed=4)                     # windows of 12 s at 0, 10 and 13 s
    feats = padded.features_50hz(x, sr)
    assert feats.shape == (1250, 384) and torch.isfinite(feats).all()
    alone = padded.features_50hz(x[: 12 * sr], sr)   # the first window, encoded as a 12 s clip
    torch.testing.assert_close(feats[:500], alone[:500], atol=1e-5, rtol=0)   # before the first fade
    with pytest.raises(ValueError):
        get_encoder("whisper-tiny.en", hop_s=12.0, speech_s=12.0)


def test_whisper_bfloat16_is_a_recorded_setting_close_to_float32(whisper):
    """precision: bfloat16 runs the network under CPU autocast; it is part of the config (and so
    of every cache key), float32 features come back, about 1 % from float32's."""
    from difface_usd.engine.audio import clip_config

    bf16 = get_encoder("whisper-tiny.en", precision="bfloat16")
    assert bf16.config() == {"window_s": 30.0, "hop_s": 25.0, "precision": "bfloat16"}
    assert clip_config(bf16, 16000, 16000) == {"window_s": 30.0, "precision": "bfloat16", "one_window": True}
    assert clip_config(whisper, 16000, 16000) == {"window_s": 30.0, "one_window": True}
    sr = 16000
    x = babble(sr, 3.0, seed=5)
    ref, low = whisper.features_50hz(x, sr), bf16.features_50hz(x, sr)
    assert low.dtype == torch.float32 and low.shape == ref.shape
    rel = float((low - ref).norm() / ref.norm())
    assert 0 < rel < 0.03
    with pytest.raises(ValueError, match="precision must be one of"):
        get_encoder("whisper-tiny.en", precision="int8")
