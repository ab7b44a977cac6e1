"""The default head asset: contract, sensible deformation, bit-exact rebuild from anny."""
import importlib.util
import json

import numpy as np
import pytest
from click.testing import CliRunner

from difface_usd.assets import ARKIT_NAMES, DEFAULT_HEAD_PATH, HeadAssetError, default_head, load_head_asset
from difface_usd.errors import DiffaceError, OutputError

needs_anny = pytest.mark.skipif(importlib.util.find_spec("anny") is None, reason="anny data not installed")


def _weights(**named):
    w = np.zeros(len(ARKIT_NAMES), np.float32)
    for name, value in named.items():
        w[ARKIT_NAMES.index(name)] = value
    return w


def _aperture(head, weights):
    pose = head.pose(weights)
    return float(pose[head.regions["lip_upper_mid"], 1].mean() - pose[head.regions["lip_lower_mid"], 1].mean())


def test_contract_shapes_and_types():
    head = default_head()
    assert head is default_head()  # cached
    v = len(head.points)
    assert 4000 <= v <= 5500
    assert head.points.dtype == np.float32 and head.points.shape == (v, 3)
    assert head.faces.dtype == np.int32 and head.faces.shape[1] == 3
    assert head.faces.min() == 0 and head.faces.max() == v - 1
    assert tuple(head.blendshapes) == ARKIT_NAMES and len(ARKIT_NAMES) == 52
    assert all(b.shape == (v, 3) and b.dtype == np.float32 for b in head.blendshapes.values())
    for name in ("lips", "lip_upper_mid", "lip_lower_mid", "jaw", "eyes", "face"):
        ids = head.regions[name]
        assert ids.dtype == np.int32 and len(ids) > 0 and ids.max() < v
    assert head.pivot.shape == (3,) and head.pivot.dtype == np.float32
    assert len(head.sha256) == 64
    assert not head.points.flags.writeable


def test_metres_y_up_and_pivot_inside_the_skull():
    head = default_head()
    size = head.points.max(0) - head.points.min(0)
    assert 0.15 < size[0] < 0.25 and 0.22 < size[1] < 0.35   # a head and neck, in metres
    eyes_y = head.points[head.regions["eyes"], 1].mean()
    lips_y = head.points[head.regions["lips"], 1].mean()
    assert eyes_y > lips_y                                     # Y up
    lo, hi = head.points.min(0), head.points.max(0)
    assert np.all(head.pivot > lo) and np.all(head.pivot < hi)
    assert abs(head.pivot[0]) < 1e-6 and lips_y < head.pivot[1] < eyes_y
    assert head.pivot[2] < head.points[head.regions["lips"], 2].min() - 0.08  # well behind the face


def test_lip_aperture_opens_with_jaw_and_closes_with_mouth_close():
    head = default_head()
    assert abs(_aperture(head, _weights())) < 0.002
    assert _aperture(head, _weights(jawOpen=1.0)) > 0.02
    assert abs(_aperture(head, _weights(jawOpen=0.6, mouthClose=0.6))) < 0.004


def test_helpers_follow_the_targets():
    head = default_head()
    jaw = head.blendshapes["jawOpen"]
    assert np.all(jaw[head.regions["teeth_lower"], 1] < 0) and jaw[head.regions["tongue"], 1].mean() < -0.01
    assert np.abs(jaw[head.regions["teeth_upper"]]).max() == 0
    assert head.blendshapes["tongueOut"][head.regions["tongue"], 2].mean() > 0.01
    # a full blink brings the lids down over the eyeball's centre
    blink = head.pose(_weights(eyeBlinkLeft=1.0))
    left = head.regions["eye_left"]
    lids = np.intersect1d(head.regions["eyelids"], np.flatnonzero(head.points[:, 0] > 0))
    above = lids[head.points[lids, 1] > head.points[left, 1].mean()]
    assert blink[above, 1].min() < head.points[left, 1].mean()
    look = head.blendshapes["eyeLookUpLeft"][left]
    assert look[:, 1].max() > 0 and np.abs(head.blendshapes["eyeLookUpLeft"][head.regions["eye_right"]]).max() == 0


@needs_anny
def test_rebuild_reproduces_committed_file_bit_for_bit(tmp_path):
    from difface_cli.main import cli

    out = tmp_path / "head.npz"
    result = CliRunner().invoke(cli, ["asset", "build", "--out", str(out), "--json"])
    assert result.exit_code == 0, result.output
    assert out.read_bytes() == DEFAULT_HEAD_PATH.read_bytes()
    assert json.loads(result.output)["matches_shipped"] is True
    assert [p.name for p in tmp_path.iterdir()] == ["head.npz"]  # no temp file left behind


def test_broken_asset_file_names_the_file(tmp_path):
    bad = tmp_path / "broken.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(HeadAssetError, match="broken.npz"):
        load_head_asset(bad)
    assert issubclass(HeadAssetError, DiffaceError)


@needs_anny
def test_unwritable_destination_raises_output_error(tmp_path):
    from difface_usd.assets.build import build_head_asset

    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(OutputError, match="file"):
        build_head_asset(blocker / "head.npz")
