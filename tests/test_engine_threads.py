"""Denoising loops run single-threaded, side by side where the caller has the threads
(engine/threads.py); audio is encoded once per clip."""
import numpy as np
import pytest
import torch

from difface_usd.engine import api
from difface_usd.engine.api import load_models, synthesize
from difface_usd.engine.audio import clear_memory_cache, clip_config, get_encoder
from difface_usd.engine.threads import ENV
from difface_usd.errors import DiffaceError

SR = 16000


def _speech_like(seconds, seed=0):
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * SR)) / SR
    return ((0.3 + 0.3 * np.sin(2 * np.pi * 3 * t)) * np.sin(2 * np.pi * rng.uniform(120, 200) * t)
            ).astype(np.float32), SR


@pytest.fixture
def two_threads():
    torch.set_num_threads(2)      # the conftest resets it to 1 afterwards
    yield


def test_loops_run_at_the_sampling_count_and_the_caller_keeps_its_own(tiny_model, monkeypatch, two_threads):
    seen = {"sample": [], "encode": []}
    from difface_usd.engine import audio

    real_sample, real_encode = api.sample_many, audio.encode_clip

    def sample_spy(*args, **kwargs):
        seen["sample"].append(torch.get_num_threads())
        return real_sample(*args, **kwargs)

    def encode_spy(*args, **kwargs):
        seen["encode"].append(torch.get_num_threads())
        return real_encode(*args, **kwargs)

    monkeypatch.setattr(api, "sample_many", sample_spy)
    monkeypatch.setattr(audio, "encode_clip", encode_spy)
    synthesize(_speech_like(0.5), model=tiny_model, steps=2, sampler="ddim")
    assert set(seen["sample"]) == {1} and seen["encode"] and set(seen["encode"]) == {2}
    assert torch.get_num_threads() == 2
    monkeypatch.setenv(ENV, "2")
    seen["sample"].clear()
    synthesize(_speech_like(0.5), model=tiny_model, steps=2, sampler="ddim")
    assert set(seen["sample"]) == {2}


@pytest.mark.parametrize("shipped", [False, True])
def test_the_default_gives_the_same_bits_whatever_the_callers_thread_count(tiny_model, shipped, monkeypatch):
    """Sampling runs on one thread unless told otherwise, and Whisper's products give the same bits
    at 1 and 2 threads: a result does not depend on the machine's core count. The opt-in
    ``$DIFFACE_SAMPLING_THREADS=2`` may move the last bit on some CPUs (seen on an AMD EPYC:
    6e-8 on the face), never more than float32 rounding."""
    models = load_models(None if shipped else tiny_model)
    audio = _speech_like(1.3, seed=3)
    run = lambda: synthesize(audio, model=models, steps=3, sampler="ddpm", guidance=0.5, seed=7, samples=2)  # noqa: E731
    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)
        one = run()
        torch.set_num_threads(2)
        two = run()
        monkeypatch.setenv(ENV, "2")
        override = run()
    finally:
        torch.set_num_threads(before)
    assert np.array_equal(one.face, two.face) and np.array_equal(one.head, two.head)
    np.testing.assert_allclose(override.face, two.face, rtol=0, atol=1e-6)
    np.testing.assert_allclose(override.head, two.head, rtol=0, atol=1e-6)


def test_a_lines_face_and_head_loops_run_side_by_side_when_the_caller_has_two_threads(tiny_model, monkeypatch):
    """A 2-thread caller runs the face and head loops at once, each at one thread, with the bits of
    running them in turn (a 1-thread caller, as a batch worker is); progress still counts every
    step once, in order, to the total."""
    import threading

    models = load_models(tiny_model)
    audio = _speech_like(1.1, seed=5)
    seen, inside, overlap = [], [0], [0]
    lock = threading.Lock()

    def spy(real):
        def loop(*args, **kwargs):
            with lock:
                inside[0] += 1
                overlap[0] = max(overlap[0], inside[0])
            seen.append((threading.current_thread().name, torch.get_num_threads()))
            try:
                return real(*args, **kwargs)
            finally:
                with lock:
                    inside[0] -= 1
        return loop

    for name in ("sample_many", "sample_in_windows"):       # the tiny head samples 1.1 s in windows
        monkeypatch.setattr(api, name, spy(getattr(api, name)))
    steps, results = {1: [], 2: []}, {}
    before = torch.get_num_threads()
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            seen.clear()
            results[threads] = synthesize(audio, model=models, steps=40, sampler="ddim", guidance=0.5, seed=2,
                                          progress=lambda done, total, t=threads: steps[t].append((done, total)))
            assert len(seen) == 2 and {n for _, n in seen} == {1}
            named = {name.startswith("difface-loop") for name, _ in seen}
            assert named == ({True} if threads == 2 else {False}), seen
            assert torch.get_num_threads() == threads
    finally:
        torch.set_num_threads(before)
    assert overlap[0] == 2                  # at 2 threads the two loops were running together
    assert np.array_equal(results[1].face, results[2].face) and np.array_equal(results[1].head, results[2].head)
    for threads in (1, 2):
        done = [d for d, _ in steps[threads]]
        assert done == sorted(done) and done[-1] == 80 and {t for _, t in steps[threads]} == {80}


def test_an_error_in_one_side_by_side_loop_is_raised_after_the_other_finishes(tiny_model, monkeypatch, two_threads):
    real, finished = api.sample_many, []

    def failing(model, clips, plan, **kwargs):
        if model.decoder.out_features == 3:                  # the head loop
            raise RuntimeError("head loop broke")
        out = real(model, clips, plan, **kwargs)
        finished.append(True)
        return out

    monkeypatch.setattr(api, "sample_many", failing)
    with pytest.raises(RuntimeError, match="head loop broke"):
        synthesize(_speech_like(0.6), model=tiny_model, steps=3, sampler="ddim")
    assert finished == [True]


@pytest.mark.parametrize("raw", ["0", "-1", "two", "1.5"])
def test_a_bad_sampling_thread_count_is_one_clear_error(tiny_model, monkeypatch, raw):
    monkeypatch.setenv(ENV, raw)
    with pytest.raises(DiffaceError, match=f"DIFFACE_SAMPLING_THREADS must be a whole number >= 1, got '{raw}'"):
        synthesize(_speech_like(0.5), model=tiny_model, steps=1)


def test_face_and_head_share_one_whisper_encoding_where_their_windows_agree():
    """The shipped face (hop 25) and head (hop 10, speech 12 s) encoders give the same features for
    a clip that fits one window, so a short line is encoded once; a line over 12 s twice."""
    models = load_models()
    face, head = (get_encoder(*models.get(p).encoder_spec[:1], **models.get(p).encoder_spec[1]) for p in api.PARTS)
    for seconds, shared in [(2.0, True), (7.99, True), (8.01, False), (40.0, False)]:
        n = int(seconds * SR)
        assert (clip_config(face, n, SR) == clip_config(head, n, SR)) is shared, seconds
    from difface_usd.engine.audio import whisper

    calls = []
    real = whisper.WhisperTinyEnEncoder.features_50hz
    whisper.WhisperTinyEnEncoder.features_50hz = lambda self, *a: calls.append(1) or real(self, *a)
    try:
        clear_memory_cache()
        synthesize(_speech_like(2.0), model=models, steps=1, sampler="ddim")
        assert len(calls) == 1
        short = _speech_like(2.0)[0]
        assert torch.equal(face.encode(short, SR, 60), head.encode(short, SR, 60))
    finally:
        whisper.WhisperTinyEnEncoder.features_50hz = real
