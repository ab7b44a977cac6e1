"""Property tests (hypothesis) of the three readers users feed: the audio decoder, the stage
reader and the edit reader. Any input gives a finite result or a clean DiffaceError; never another
exception, never NaN handed on. Example counts stay modest for CI time."""
from __future__ import annotations

import math
import tempfile
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from pxr import Gf, Sdf, Usd, Vt

from difface_usd.audio_io import check_audio, load_audio
from difface_usd.errors import DiffaceError
from difface_usd.stage.edits import read_edit
from difface_usd.stage.request import find_targets
from difface_usd.stage.timing import ShotTiming
from helpers_usd import N_VERTICES, tiny_shot

FACE = "/Shot/Head/Face"
FEW = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True, width=32)
INT32 = st.integers(min_value=-2**31, max_value=2**31 - 1)


def _finite_or_clean_error(call):
    try:
        result = call()
    except DiffaceError as exc:
        assert str(exc) and "\n" not in str(exc)
        return None
    return result


# --- the audio decoder -------------------------------------------------------------------------

@FEW
@given(data=st.binary(max_size=3000), header=st.sampled_from([b"", b"RIFF", b"RIFF\x24\x00\x00\x00WAVEfmt ",
                                                              b"fLaC", b"OggS"]))
def test_decoder_on_arbitrary_bytes(data, header):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "clip.wav"
        path.write_bytes(header + data)
        decoded = _finite_or_clean_error(lambda: load_audio(path))
    if decoded is not None:
        samples, rate = decoded
        assert samples.dtype == np.float32 and samples.ndim == 1 and np.all(np.isfinite(samples)) and rate > 0


@FEW
@given(samples=hnp.arrays(np.float32, st.tuples(st.integers(0, 4000), st.integers(1, 3)), elements=ANY_FLOAT),
       rate=st.sampled_from([8000, 16000, 22050, 44100]), subtype=st.sampled_from(["FLOAT", "PCM_16", "DOUBLE"]))
def test_decoder_on_real_files_with_any_content(samples, rate, subtype):
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "clip.wav"
        sf.write(str(path), samples, rate, subtype=subtype)
        decoded = _finite_or_clean_error(lambda: load_audio(path))
    if decoded is not None:
        assert np.all(np.isfinite(decoded[0])) and decoded[1] == rate


@FEW
@given(samples=hnp.arrays(st.sampled_from([np.float32, np.float64, np.int16, np.int32]),
                          st.one_of(st.tuples(st.integers(0, 4000)), st.tuples(st.integers(0, 2000), st.integers(1, 3)),
                                    hnp.array_shapes(min_dims=3, max_dims=3, max_side=4))),
       rate=st.one_of(st.integers(-10, 50000), st.floats(allow_nan=True)))
def test_check_audio_on_any_array(samples, rate):
    checked = _finite_or_clean_error(lambda: check_audio(samples, rate))
    if checked is not None:
        assert checked.dtype == np.float32 and checked.ndim == 1 and np.all(np.isfinite(checked))


# --- the stage reader --------------------------------------------------------------------------

@pytest.fixture(scope="module")
def shot_stage(tmp_path_factory):
    return Usd.Stage.Open(str(tiny_shot(tmp_path_factory.mktemp("prop_shot"), seconds=1.0)))


def _author(layer: Sdf.Layer, prim: str, name: str, type_name, value) -> None:
    spec = Sdf.CreatePrimInLayer(layer, prim)
    Sdf.AttributeSpec(spec, name, type_name, Sdf.VariabilityUniform).default = value


TOKENS = st.one_of(st.sampled_from(["default", "ddim", "ddpm", "audio", "unconditional", ""]), st.text(max_size=8))


@FEW
@given(guidance=ANY_FLOAT, samples=INT32, steps=INT32, seed=INT32, sampler=TOKENS, conditioning=TOKENS,
       offset=st.floats(allow_nan=True, allow_infinity=True), start=st.floats(allow_nan=True, allow_infinity=True),
       tcps=st.one_of(st.sampled_from([24.0, 30.0]), st.floats(allow_nan=True, allow_infinity=True)))
@example(guidance=0.5, samples=2, steps=0, seed=3, sampler="ddim", conditioning="audio", offset=0.25, start=1.0,
         tcps=24.0).via("a valid shot reads")
def test_stage_reader_gives_finite_settings_or_a_clean_error(shot_stage, guidance, samples, steps, seed, sampler,
                                                            conditioning, offset, start, tcps):
    session = shot_stage.GetSessionLayer()
    session.Clear()
    with Sdf.ChangeBlock():
        for name, type_name, value in (("difface:guidanceScale", Sdf.ValueTypeNames.Float, guidance),
                                       ("difface:samples", Sdf.ValueTypeNames.Int, samples),
                                       ("difface:steps", Sdf.ValueTypeNames.Int, steps),
                                       ("difface:seed", Sdf.ValueTypeNames.Int, seed),
                                       ("difface:sampler", Sdf.ValueTypeNames.Token, sampler),
                                       ("difface:conditioning", Sdf.ValueTypeNames.Token, conditioning)):
            _author(session, FACE, name, type_name, value)
        _author(session, "/Shot/Audio", "mediaOffset", Sdf.ValueTypeNames.Double, offset)
        _author(session, "/Shot/Audio", "startTime", Sdf.ValueTypeNames.TimeCode, Sdf.TimeCode(start))
        session.timeCodesPerSecond = tcps
    try:
        targets = _finite_or_clean_error(lambda: find_targets(shot_stage))
    finally:
        session.Clear()
    valid = (0 <= guidance <= 20 or -math.inf < guidance < 0) and 1 <= samples <= 64 and 0 <= steps <= 10_000 and \
        seed >= 0 and sampler in ("default", "ddim", "ddpm") and conditioning == "audio" and 0 <= offset < 0.5 and \
        math.isfinite(start) and tcps in (24.0, 30.0)
    assert targets or not valid                     # nothing refused that is valid
    for target in targets or []:
        s = target.settings
        assert s.guidance is None or 0 <= s.guidance <= 20
        assert 1 <= s.samples <= 64 and 0 <= s.seed and (s.steps is None or s.steps >= 1)
        assert s.sampler in (None, "ddim", "ddpm") and s.conditioning in ("audio", "unconditional")
        assert math.isfinite(target.shot.start) and target.shot.n_frames >= 1 and math.isfinite(target.shot.tcps)
        assert np.all(np.isfinite(target.face.rest)) and np.all(np.isfinite(target.head.pivot))
        assert target.audio is None or np.all(np.isfinite(target.audio.samples))


# --- the edit reader ---------------------------------------------------------------------------

SHOT = ShotTiming(1.0, 24, 24.0)
KEY_POINTS = hnp.arrays(np.float32, st.sampled_from([(N_VERTICES, 3), (5, 3)]), elements=ANY_FLOAT)
QUATS = st.tuples(ANY_FLOAT, ANY_FLOAT, ANY_FLOAT, ANY_FLOAT)


@FEW
@given(ranges=st.lists(st.tuples(ANY_FLOAT, ANY_FLOAT), max_size=3),
       part=st.one_of(st.sampled_from(["face", "head", "both"]), st.text(max_size=6)),
       face_keys=st.dictionaries(st.floats(-5, 40, allow_nan=False), KEY_POINTS, max_size=2),
       head_keys=st.dictionaries(st.floats(-5, 40, allow_nan=False), QUATS, max_size=2), enabled=st.booleans())
@example(ranges=[(5.0, 9.0)], part="face", face_keys={7.0: np.zeros((N_VERTICES, 3), np.float32)},
         head_keys={3.0: (1.0, 0.0, 0.0, 0.0)}, enabled=True).via("a valid edit reads")
def test_edit_reader_gives_finite_edits_or_a_clean_error(ranges, part, face_keys, head_keys, enabled):
    layer = Sdf.Layer.CreateAnonymous("edit.usda")
    stage = Usd.Stage.Open(layer)
    prim = stage.DefinePrim(FACE, "Mesh")
    prim.ApplyAPI("DiffaceEditAPI", "fix")
    prim.GetAttribute("difface:edit:fix:enabled").Set(enabled)
    prim.GetAttribute("difface:edit:fix:ranges").Set(Vt.Vec2fArray([Gf.Vec2f(*r) for r in ranges]))
    prim.GetAttribute("difface:edit:fix:part").Set(part)
    for time, points in face_keys.items():
        prim.GetAttribute("difface:edit:fix:points").Set(Vt.Vec3fArray.FromNumpy(points), time)
    for time, quat in head_keys.items():
        prim.GetAttribute("difface:edit:fix:orient").Set(Gf.Quatf(*quat), time)
    edit = _finite_or_clean_error(lambda: read_edit(prim, "fix", SHOT, N_VERTICES))
    if edit is None:
        return
    assert edit.part in ("face", "head", "both")
    for first, last in edit.ranges:
        assert math.isfinite(first) and math.isfinite(last) and first <= last
    for frame, points in edit.face_keys.items():
        assert 0 <= frame < SHOT.n_frames and points.shape == (N_VERTICES, 3) and np.all(np.isfinite(points))
    for frame, quat in edit.head_keys.items():
        assert 0 <= frame < SHOT.n_frames and np.all(np.isfinite(quat)) and np.any(quat)
