"""Long lines in overlapping windows (engine/long_lines.py): plan, continuity, edits, determinism."""
import json
import shutil

import numpy as np
import pytest

from difface_usd.engine.api import Edits, load_models, synthesize
from difface_usd.engine.long_lines import Windowing, windowing
from helpers_engine import make_clip, trained_models


def test_window_starts_cover_the_line_with_the_overlap():
    plan = Windowing(window=40, overlap=10)
    assert plan.starts(40) == [0] and plan.starts(12) == [0]
    assert plan.starts(100) == [0, 30, 60]                 # the last window ends at frame 100
    assert plan.starts(101) == [0, 30, 60, 61]
    with pytest.raises(ValueError):
        Windowing(window=40, overlap=40)
    assert windowing({"defaults": {"steps": 5}}) is None
    assert windowing({"defaults": {"window": 40, "overlap": 10}}) == plan


@pytest.fixture(scope="module")
def windowed(tmp_path_factory):
    """The test head model with windows of 40 frames (overlap 10) in its JSON."""
    out = tmp_path_factory.mktemp("windowed")
    for suffix in (".safetensors", ".json"):
        shutil.copy(f"{trained_models()}/head{suffix}", out / f"head{suffix}")
    config = json.loads((out / "head.json").read_text())
    config["defaults"].update(window=40, overlap=10)
    (out / "head.json").write_text(json.dumps(config))
    return load_models(out)


def test_windowed_line_is_continuous_deterministic_and_keeps_edits(windowed):
    clip = make_clip(3, seconds=4.0)                        # 120 frames: windows at 0, 30, 60, 80
    audio = (clip.audio, clip.sample_rate)
    n = 120
    mask = np.zeros(n, bool)
    mask[[5, 50, 119]] = True
    values = np.zeros((n, 3), np.float32)
    values[mask] = [[0.1, -0.05, 0.02]] * 3
    run = lambda: synthesize(audio, model=windowed, parts=("head",), samples=2, seed=4,
                             edits=Edits(head_values=values, head_mask=mask)).head
    a, b = run(), run()
    assert a.shape == (2, n, 3) and np.array_equal(a, b)
    np.testing.assert_array_equal(a[:, mask], np.broadcast_to(values[mask], (2, 3, 3)))
    assert not np.array_equal(a[0], a[1])
    # no seam where a window takes over: the step there is like the clip's other steps
    steps = np.linalg.norm(np.diff(a, axis=1), axis=-1)
    boundary = steps[:, [39, 69, 99]]                       # last carried frame -> first new one
    assert boundary.max() <= 3 * np.percentile(steps, 99)


def test_short_lines_are_sampled_whole(windowed):
    clip = make_clip(5, seconds=1.0)                        # 30 frames < one window
    plain = load_models(trained_models())
    whole = synthesize((clip.audio, clip.sample_rate), model=plain, parts=("head",), seed=1).head
    same = synthesize((clip.audio, clip.sample_rate), model=windowed, parts=("head",), seed=1).head
    assert np.array_equal(whole, same)
