"""``synthesize()`` end to end on briefly trained models: shapes, determinism, edits, errors."""
import numpy as np
import pytest
import soundfile as sf

from difface_usd.engine.api import Edits, load_models, synthesize
from difface_usd.engine.checkpoints import sha256_file
from difface_usd.errors import AudioError, EditError, ModelError, TopologyError
from helpers_engine import SR, make_clip, trained_models


@pytest.fixture(scope="module")
def models():
    return load_models(trained_models())


@pytest.fixture(scope="module")
def clip():
    return make_clip(77, seconds=2.0)


def _synth(models, clip, **kw):
    kw.setdefault("steps", 10)
    return synthesize((clip.audio, clip.sample_rate), model=models, **kw)


@pytest.mark.parametrize("seconds,frames", [(2.0, 60), (1.234, 37)])
def test_shapes_follow_the_audio_duration(models, seconds, frames):
    c = make_clip(3, seconds=seconds)
    s = _synth(models, c, samples=2)
    assert s.face.shape == (2, frames, 40, 3) and s.face.dtype == np.float32
    assert s.head.shape == (2, frames, 3) and s.head.dtype == np.float32 and s.fps == 30.0
    assert not np.array_equal(s.face[0], s.face[1])           # samples differ


def test_bit_identical_for_the_same_seed(models, clip):
    a, b = _synth(models, clip, seed=3), _synth(models, clip, seed=3)
    assert np.array_equal(a.face, b.face) and np.array_equal(a.head, b.head)
    c = _synth(models, clip, seed=4)
    assert not np.array_equal(a.face, c.face) and not np.array_equal(a.head, c.head)


def test_file_input_equals_array_input(models, clip, tmp_path):
    path = tmp_path / "line.flac"
    stereo = np.stack([clip.audio, clip.audio], axis=1)
    sf.write(path, stereo, SR, subtype="PCM_24")
    decoded, sr = sf.read(path, dtype="float32")
    a = synthesize(path, model=models, steps=5)
    b = synthesize((decoded, sr), model=models, steps=5)
    assert np.array_equal(a.face, b.face)
    assert a.provenance["audio_sha256"] == b.provenance["audio_sha256"]


def test_the_face_listens_to_the_audio(models):
    """On a training clip the conditional model (s = 1) tracks the mouth much better than the
    unconditional one (s = 0): the audio -> motion relation was learned, not hard-coded."""
    c = make_clip(0, seconds=3.0)   # same template, clip of the training set
    err = {s: np.abs(_synth(models, c, guidance=s, steps=25, samples=2, parts=("face",)).face - c.vertices).mean()
           for s in (0.0, 1.0)}
    assert err[1.0] < 0.5 * err[0.0]


def test_face_keyframes_are_exact_on_a_user_template(models, clip):
    rest = models.face.template + np.float32(0.01)
    values = np.repeat(rest[None], clip.n_frames, 0) + np.random.default_rng(0).normal(0, 0.003, (clip.n_frames, 40, 3)).astype(np.float32)
    mask = np.zeros(clip.n_frames, bool)
    mask[[0, 20, 21, 59]] = True
    s = _synth(models, clip, samples=2, template=rest, edits=Edits(face_values=values, face_mask=mask))
    assert np.array_equal(s.face[:, mask], np.broadcast_to(values[mask], (2, 4, 40, 3)))
    assert abs(s.face[:, ~mask].mean(axis=(0, 1)) - rest).mean() < 0.01   # displacement on the user's rest


@pytest.mark.parametrize("index", [1, 2, 61, 62])
def test_head_in_between_holds_and_blends_without_a_seam(models, index):
    """Regenerate frames 30..59 between known frames: known frames hold (< 0.5 deg) and the jump
    into and out of the gap is no larger than the 95th percentile of the clip's own frame-to-frame
    motion, on clips of the fixture's training set (1, 2) and on clips it never saw (61, 62)."""
    c = make_clip(index, seconds=3.0)
    n = c.n_frames
    mask = (np.arange(n) < 30) | (np.arange(n) >= 60)
    s = _synth(models, c, samples=3, steps=50, sampler="ddpm", parts=("head",),
               edits=Edits(head_values=c.head, head_mask=mask))
    assert np.degrees(np.abs(s.head[:, mask] - c.head[mask]).max()) < 0.5
    speed = np.linalg.norm(np.diff(s.head, axis=1), axis=-1)     # [samples, n - 1]
    boundary = speed[:, [29, 59]]
    typical = np.percentile(np.linalg.norm(np.diff(c.head, axis=0), axis=-1), 95)
    assert boundary.max() <= typical, (boundary, typical)


@pytest.mark.parametrize("index", [61, 62, 63])
def test_head_keyframes_hold_and_join_the_motion_without_a_seam(models, index):
    """Sparse keyframes (every 30th frame, unseen clips, a model trained for seconds): they hold
    exactly, bend the motion towards them, and the step into and out of each is no larger than the
    clip's own 95th-percentile step. Pasting alone (blend 0) leaves a jump there."""
    c = make_clip(index, seconds=3.0)
    mask = np.arange(c.n_frames) % 30 == 0
    keys = np.nonzero(mask)[0][1:]
    kw = dict(samples=3, steps=50, sampler="ddpm", parts=("head",))
    edited = _synth(models, c, edits=Edits(head_values=c.head, head_mask=mask), **kw).head
    pasted = _synth(models, c, edits=Edits(head_values=c.head, head_mask=mask, head_blend_s=0.0), **kw).head
    free = _synth(models, c, **kw).head
    assert np.degrees(np.abs(edited[:, mask] - c.head[mask]).max()) < 0.5
    gap = lambda h: np.abs(h[:, keys - 1] - c.head[keys]).mean()  # noqa: E731
    assert gap(edited) < 0.8 * gap(free)
    typical = np.percentile(np.linalg.norm(np.diff(c.head, axis=0), axis=-1), 95)
    seam = lambda h: np.linalg.norm(h[:, np.r_[keys - 1, keys]] - h[:, np.r_[keys, keys + 1]], axis=-1).max()  # noqa: E731
    assert seam(edited) <= typical < seam(pasted), (seam(edited), typical, seam(pasted))


def test_edit_blend_is_validated_and_recorded(models, clip):
    with pytest.raises(EditError, match="head_blend_s"):
        _synth(models, clip, parts=("head",), edits=Edits(head_blend_s=-1.0))
    s = _synth(models, clip, parts=("head",), edits=Edits(head_blend_s=0.25))
    assert s.provenance["parts"]["head"]["edit_blend_s"] == 0.25


def test_unconditional_needs_frames(models):
    s = synthesize(None, model=models, frames=17, steps=4)
    assert s.face.shape == (1, 17, 40, 3) and s.provenance["audio_sha256"] is None
    with pytest.raises(EditError, match="frames"):
        synthesize(None, model=models)


def test_provenance_and_progress(models, clip):
    seen = []
    s = _synth(models, clip, steps=6, sampler="ddpm", guidance=0.25, progress=lambda d, t: seen.append((d, t)))
    face = s.provenance["parts"]["face"]
    assert face["model_sha256"] == sha256_file(models.face.path)
    assert (face["sampler"], face["steps"], face["guidance"]) == ("ddpm", 6, 0.25)
    assert s.provenance["tool_version"] and len(s.provenance["audio_sha256"]) == 64
    assert seen[-1] == (12, 12) and len(seen) == 12


@pytest.mark.parametrize("kwargs,error,match", [
    ({"template": np.zeros((39, 3), np.float32)}, TopologyError, "39"),
    ({"edits": Edits(face_values=np.zeros((5, 40, 3)), face_mask=np.ones(5, bool))}, EditError, "face_mask"),
    ({"edits": Edits(head_mask=np.ones(60, bool))}, EditError, "head_values"),
    ({"steps": 501}, ModelError, "face.safetensors"),
    ({"sampler": "euler"}, ModelError, "euler"),
    ({"style": "nobody"}, ModelError, "nobody"),
])
def test_bad_requests_raise_named_errors(models, clip, kwargs, error, match):
    with pytest.raises(error, match=match):
        _synth(models, clip, **kwargs)


def test_silent_audio_is_an_audio_error(models, tmp_path):
    path = tmp_path / "silence.wav"
    sf.write(path, np.zeros(SR, np.float32), SR)
    with pytest.raises(AudioError, match="silence.wav"):
        synthesize(path, model=models)
