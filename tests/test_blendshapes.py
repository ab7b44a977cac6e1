"""The weight solver, ARKit name matching and the curve exports (numpy/scipy only, no USD)."""
import json

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from difface_usd.assets import ARKIT_NAMES, default_head
from difface_usd.blendshapes import SolverConfig, WeightSolver, fit_error
from difface_usd.blendshapes.exports import (LIVELINK_COLUMNS, Curves, curves_json, head_yaw_pitch_roll,
                                             livelink_csv, timecode)
from difface_usd.blendshapes.names import NameMap, NameMapError, load_name_map, match_targets
from difface_usd.corpus.rig import speech_weights
from difface_usd.corpus.style import SpeakingStyle
from difface_usd.metrics import bilabial_closure_rate

DEMO = json.loads((__import__("pathlib").Path(__file__).resolve().parents[1] /
                   "difface_usd/data/demo/line.json").read_text())


@pytest.fixture(scope="module")
def head_solver():
    head = default_head()
    return head, WeightSolver(head.basis(), head.points)


def test_weights_inside_the_box_are_recovered(head_solver):
    head, _ = head_solver
    exact = WeightSolver(head.basis(), head.points, SolverConfig(ridge=0.0, sparsity=0.0))
    truth = np.random.default_rng(0).uniform(0, 1, (40, len(ARKIT_NAMES))).astype(np.float32)
    truth[:, ::3] = 0.0                                           # some channels exactly at the lower bound
    weights = exact.solve(head.pose(truth))
    assert fit_error(exact, head.pose(truth), weights).max_mm < 1e-3
    assert weights.min() >= 0.0 and weights.max() <= 1.0


def test_out_of_box_targets_get_the_exact_bounded_minimiser(head_solver):
    head, solver = head_solver
    raw = np.random.default_rng(1).uniform(-0.6, 1.6, (12, len(ARKIT_NAMES))).astype(np.float32)
    weights = solver.solve(head.pose(raw))
    assert weights.min() >= 0.0 and weights.max() <= 1.0 and ((weights == 0) | (weights == 1)).any()
    # same objective as the solver (normal matrix incl. ridge, sparsity shift), solved by scipy's BVLS
    for frame in range(3):
        rhs = (head.pose(raw[frame]) - head.points).reshape(-1) @ solver._project - solver._shift
        ref = lsq_linear(solver._chol.T, np.linalg.solve(solver._chol, rhs), bounds=(0, 1), method="bvls").x
        np.testing.assert_allclose(weights[frame], ref, atol=2e-4)


def test_corpus_speech_is_reproduced_on_the_lips_and_closures_survive(head_solver):
    head, solver = head_solver
    fps = 30.0
    truth = speech_weights(DEMO["phonemes"], int(round(DEMO["duration"] * fps)), fps, SpeakingStyle(),
                           np.random.default_rng(0))
    points = head.pose(np.clip(truth, 0, 1)) + np.random.default_rng(2).normal(0, 2e-5, (len(truth), 1, 3))
    weights = solver.solve(points)
    lips = fit_error(solver, points, weights, head.regions["lips"])
    assert lips.mean_mm < 0.1 and lips.max_mm < 0.5
    up, lo = head.regions["lip_upper_mid"], head.regions["lip_lower_mid"]
    closed = bilabial_closure_rate(points, up, lo, DEMO["phonemes"], fps)
    assert closed == pytest.approx(1.0)
    assert bilabial_closure_rate(solver.pose(weights), up, lo, DEMO["phonemes"], fps) == closed


def test_solver_refuses_mismatched_points(head_solver):
    _, solver = head_solver
    with pytest.raises(ValueError, match="rest pose"):
        solver.solve(np.zeros((2, 10, 3)))


def test_matching_exact_case_insensitive_and_mapped():
    rig = ["JawOpen", "eyeBlinkLeft", "lipsTogether", "custom_smirk"]
    m = match_targets(rig)
    assert m.channel_of == {"JawOpen": "jawOpen", "eyeBlinkLeft": "eyeBlinkLeft"}
    assert m.unmapped == ("lipsTogether", "custom_smirk") and "mouthClose" in m.missing
    mapped = match_targets(rig, NameMap({"mouthClose": "lipsTogether"}, "map.json"))
    assert mapped.channel_of["lipsTogether"] == "mouthClose" and mapped.unmapped == ("custom_smirk",)
    assert mapped.channel_indices() == [ARKIT_NAMES.index(n) for n in ("jawOpen", "eyeBlinkLeft", "mouthClose")]


@pytest.mark.parametrize("mapping,targets,message", [
    ({"jawOpenn": "A"}, ["A"], "jawOpenn is not ARKit"),
    ({"jawOpen": "A", "mouthClose": "A"}, ["A"], "both map to A"),
    ({"jawOpen": ""}, ["A"], "non-empty"),
    ({"jawOpen": "Missing"}, ["A"], "names target\\(s\\) Missing that the rig does not have"),
    (None, ["foo", "bar"], "none of its 2 blendshape target"),
])
def test_bad_name_maps_and_rigs_without_arkit_shapes(mapping, targets, message):
    with pytest.raises(NameMapError, match=message):
        match_targets(targets, NameMap(mapping, "map.json") if mapping is not None else None, where="/Char/Face")


def test_name_map_files(tmp_path):
    good = tmp_path / "map.json"
    good.write_text(json.dumps({"jawOpen": "CTRL_jaw"}))
    assert load_name_map(good).mapping == {"jawOpen": "CTRL_jaw"}
    for text in ("{not json", "[1, 2]", "{}"):
        (tmp_path / "bad.json").write_text(text)
        with pytest.raises(NameMapError, match="bad.json"):
            load_name_map(tmp_path / "bad.json")


def test_livelink_csv_layout_and_timecodes():
    assert LIVELINK_COLUMNS[:3] == ("EyeBlinkLeft", "EyeLookDownLeft", "EyeLookInLeft")
    assert LIVELINK_COLUMNS[14:18] == ("JawForward", "JawLeft", "JawRight", "JawOpen")
    assert LIVELINK_COLUMNS[51:55] == ("TongueOut", "HeadYaw", "HeadPitch", "HeadRoll") and len(LIVELINK_COLUMNS) == 61
    assert timecode(0, 24) == "00:00:00:00.000" and timecode(3725 * 24 + 5, 24) == "01:02:05:05.000"
    assert timecode(30.5, 30) == "00:00:01:00.500"
    weights = np.zeros((3, 52), np.float32)
    weights[:, ARKIT_NAMES.index("jawOpen")] = [0.0, 0.5, 1.0]
    yaw = np.radians(20.0)
    quats = np.array([[np.cos(yaw / 2), 0, np.sin(yaw / 2), 0]] * 3)    # about +Y
    curves = Curves(times=np.array([1.0, 2.0, 3.0]), fps=24.0, weights=weights, head_ypr=head_yaw_pitch_roll(quats))
    rows = livelink_csv(curves).splitlines()
    header = rows[0].split(",")
    assert header[:2] == ["Timecode", "BlendShapeCount"] and tuple(header[2:]) == LIVELINK_COLUMNS
    last = rows[3].split(",")
    assert last[0] == "00:00:00:03.000" and last[1] == "61"
    assert float(last[2 + header[2:].index("JawOpen")]) == 1.0
    assert float(last[2 + header[2:].index("HeadYaw")]) == pytest.approx(yaw, abs=1e-6)
    data = curves_json(curves, {"stage": "shot.usda"})
    assert data["blendShapes"]["jawOpen"] == [0.0, 0.5, 1.0] and data["head"]["yaw"][0] == pytest.approx(yaw, abs=1e-6)
    with pytest.raises(ValueError):
        Curves(times=np.array([1.0]), fps=24.0, weights=np.full((1, 52), np.nan, np.float32))
