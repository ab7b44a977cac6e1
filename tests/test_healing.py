"""Healed blinks (difface_usd.assets.healing): the default head's eyelids close without a folded
or over-stretched triangle, the rest of the face is untouched, and the engine applies it."""
import numpy as np
import pytest

from difface_usd.assets import ARKIT_INDEX, default_head
from difface_usd.assets.healing import HEALED_TARGETS, healed_blinks, known_gate
from difface_usd.characters.template import default_template

RULE = 3.0                       # issue 9: no triangle flips or stretches more than 3x


@pytest.fixture(scope="module")
def skin_faces():
    head = default_head()
    skin = np.zeros(len(head.points), bool)
    skin[head.regions["skin"]] = True
    return head.faces[skin[head.faces].all(axis=1)]


def _health(rest, poses, faces):
    """(flipped triangles, worst edge ratio either way) over ``poses`` [N, V, 3]."""
    def geometry(p):
        a, b, c = (p[..., faces[:, k], :].astype(np.float64) for k in range(3))
        return np.cross(b - a, c - a), np.stack([np.linalg.norm(x, axis=-1) for x in (b - a, c - b, a - c)], -1)

    n0, e0 = geometry(rest)
    n, e = geometry(poses)
    ratio = e / e0
    return int(((n * n0).sum(-1) < 0).any(axis=0).sum()), float(max(ratio.max(), 1 / ratio.min()))


def _blink_poses(weights, *, healed: bool):
    """The default head closing both eyes at each weight, by the shipped or the healed targets."""
    head = default_head()
    basis = head.basis()[[ARKIT_INDEX[n] for n in HEALED_TARGETS]].astype(np.float64)
    if healed:
        h = healed_blinks()
        basis[:, h.vertices] += h.changes
    return head.points + np.einsum("w,kvj->wvj", np.asarray(weights), basis)


def test_shipped_blinks_break_the_rule_and_healed_ones_keep_it(skin_faces):
    head = default_head()
    weights = np.linspace(0.0, 1.15, 47)                # the closing path, the model's overshoot included
    flips, worst = _health(head.points, _blink_poses(weights, healed=False), skin_faces)
    assert flips >= 40 and worst > 4.5                    # what the model learned (docs/characters.md)
    flips, worst = _health(head.points, _blink_poses(weights, healed=True), skin_faces)
    assert flips == 0 and worst < RULE


def test_healed_blinks_with_the_eyes_looking_around(skin_faces):
    head = default_head()
    basis = head.basis()
    for side in ("Left", "Right"):
        for look in ("Down", "Up", "In", "Out"):
            poses = _blink_poses(np.linspace(0.0, 1.0, 21), healed=True) + 0.3 * basis[ARKIT_INDEX[f"eyeLook{look}{side}"]]
            flips, worst = _health(head.points, poses, skin_faces)
            assert flips == 0 and worst < RULE, (side, look)


def test_apply_heals_a_blink_and_nothing_else():
    head = default_head()
    h = healed_blinks()
    weights = np.array([0.0, 0.3, 0.8, 1.0])
    shipped = _blink_poses(weights, healed=False).astype(np.float32)
    smile = head.pose(np.eye(52)[ARKIT_INDEX["mouthSmileLeft"]])
    face = np.stack([shipped, np.broadcast_to(smile, shipped.shape)])            # [S=2, N=4, V, 3]
    out = h.apply(face, head.points)
    np.testing.assert_allclose(out[0], _blink_poses(weights, healed=True), atol=2e-6)
    assert np.array_equal(out[0, 0], head.points)                               # rest stays rest, bit for bit
    lips = head.regions["lips"]
    assert np.array_equal(out[:, :, lips], face[:, :, lips])                    # off the eyes: untouched
    assert np.abs(out[1] - face[1]).max() < 1e-4                                # a smile is no blink
    assert np.array_equal(h.apply(face, head.points), out)                      # same input, same bits


def test_gate_keeps_known_frames_and_eases_in():
    mask = np.zeros(20, bool)
    mask[[5, 6]] = True
    gate = known_gate(mask, 20, radius=4.0)
    assert gate[5] == gate[6] == 0.0 and gate[0] == gate[12] == 1.0
    assert 0.0 < gate[8] < gate[9] < 1.0
    assert known_gate(None, 20, 4.0) is None
    assert np.array_equal(known_gate(mask, 20, 0.0), (~mask).astype(float))


def test_healing_belongs_to_the_shipped_head():
    h = healed_blinks()
    assert h.applies_to(default_template().points)
    assert not h.applies_to(default_template().points * 1.01)
    assert not h.applies_to(np.zeros((40, 3), np.float32))


def test_engine_heals_the_default_heads_blinks_and_keeps_keyframes(skin_faces):
    """``_Job.finish`` on the shipped face model: a shipped-target blink comes out healed, and the
    known frames (a key holding the unhealed closed eye) come out bit for bit."""
    from difface_usd.engine.api import Edits, Line, _Job, load_models

    lm = load_models().face
    head = default_head()
    weights = np.concatenate([np.linspace(0, 1.05, 8), np.linspace(1.05, 0, 8), np.zeros(14)])
    shipped = _blink_poses(weights, healed=False).astype(np.float32)
    mask = np.zeros(len(weights), bool)
    mask[25] = True
    values = shipped.copy()
    values[25] = _blink_poses([1.0], healed=False)[0]
    line = Line(None, frames=len(weights), parts=("face",), edits=Edits(face_values=values, face_mask=mask))
    job = _Job.plan(lm, line=line, n_frames=len(weights), unconditional=True)
    x = lm.to_model_space(shipped, job.template)[None]
    out = job.finish(x)[0]
    assert np.array_equal(out[25], values[25])
    flips, worst = _health(head.points, out[:16], skin_faces)
    assert flips == 0 and worst < RULE


def test_a_rig_of_the_default_head_gets_the_healed_blinks(skin_faces):
    """`difface rig` writes the targets the engine's blinks are made of, so a skel-driven blink
    (blendShapes output) closes the eye without folding it, as the point cache does."""
    from difface_usd.assets.healing import healed_head
    from difface_usd.stage.rig import arkit_targets

    head = default_head()
    targets = arkit_targets("/Head/Face", head.points)
    for name in HEALED_TARGETS:
        assert np.array_equal(targets[name], healed_head().blendshapes[name])
        assert not np.array_equal(targets[name], head.blendshapes[name])
    assert np.array_equal(targets["jawOpen"], head.blendshapes["jawOpen"])
    closed = head.points + sum(targets[n] for n in HEALED_TARGETS)
    flips, worst = _health(head.points, closed[None], skin_faces)
    assert flips == 0 and worst < RULE
