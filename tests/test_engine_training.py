"""Training: loss falls, runs resume exactly, fine-tuning adds a style, loss weights and masks."""
import json

import numpy as np
import pytest
import torch

from difface_usd.datasets.base import Clip
from difface_usd.engine.checkpoints import load_model
from difface_usd.engine.training import TrainConfig, closure_weights, random_head_masks, train
from difface_usd.errors import TopologyError
from helpers_engine import make_clip, make_dataset, trained_models


def _cfg(part="face", **kw):
    base = dict(encoder="logmel", batch_size=4, channels=[16, 16, 16], val_every=2, window=30 if part == "face" else 32)
    base.update(kw)
    return TrainConfig(part, **base)


def test_validation_loss_falls_during_training():
    for part in ("face", "head"):
        cfg = json.loads((__import__("pathlib").Path(trained_models()) / f"{part}.json").read_text())
        history = cfg["training"]
        assert history["completed_steps"] == history["steps"]
    # retrain a tiny face model and compare against the untrained loss on the same fixed windows
    clips = make_dataset(6, seconds=2.0)
    from difface_usd.engine import training as tr
    from difface_usd.engine.audio import get_encoder

    enc = get_encoder("logmel")
    cfg = _cfg(steps=120, batch_size=8, lr=1e-3)
    train_clips, val_clips = tr._split(clips)
    model, norm, _ = tr._build(cfg, train_clips, enc.feature_dim, [])
    val = tr.prepare_clips(val_clips, "face", enc, norm, [], 5.0)
    before = tr.validation_loss(model, val, tr.NoiseSchedule(500), cfg)
    import tempfile
    with tempfile.TemporaryDirectory() as d:
        path = train(clips, d, cfg, progress=False)
        after = json.loads(path.with_suffix(".json").read_text())["training"]["val_loss"]
    assert after < 0.7 * before


def test_progress_callback_sees_every_step_and_the_validation_loss(tmp_path):
    clips = make_dataset(3, seconds=1.5)
    train(clips, tmp_path, _cfg(steps=2), progress=False)
    seen = []
    train(clips, tmp_path, _cfg(steps=5, val_every=2), progress=seen.append)   # resumes at step 2
    assert [s.step for s in seen] == [3, 4, 5] and {s.total for s in seen} == {5} and {s.part for s in seen} == {"face"}
    assert seen[0].val_loss is None and seen[1].val_loss is not None and seen[2].val_loss != seen[1].val_loss
    assert all(np.isfinite(s.loss) for s in seen)


def test_resume_continues_exactly(tmp_path):
    clips = make_dataset(3, seconds=1.5)
    straight = train(clips, tmp_path / "a", _cfg(steps=6, save_every=3), progress=False)
    train(clips, tmp_path / "b", _cfg(steps=3), progress=False)
    resumed = train(clips, tmp_path / "b", _cfg(steps=6), progress=False)
    ma, ca, _ = load_model(straight)
    mb, cb, _ = load_model(resumed)
    assert cb["training"]["completed_steps"] == 6
    for (ka, va), (kb, vb) in zip(ma.state_dict().items(), mb.state_dict().items()):
        assert ka == kb and torch.equal(va, vb), ka


def test_finetune_new_style_trains_only_style_and_decoder(tmp_path):
    clips = make_dataset(3, seconds=1.5)
    base = train(clips, tmp_path / "base", _cfg(steps=3), progress=False)
    actor = [make_clip(40 + i, subject="actor") for i in range(2)]
    tuned = train(actor, tmp_path / "tuned", _cfg(steps=4, init=str(base), new_style="actor"), progress=False)
    m0, _, _ = load_model(base)
    m1, cfg, _ = load_model(tuned)
    assert cfg["styles"] == ["actor"] and m1.n_styles == 1
    s0, s1 = m0.state_dict(), m1.state_dict()
    for k, v in s0.items():
        same = torch.equal(v, s1[k])
        assert same != k.startswith("decoder."), k
    from difface_usd.engine.api import synthesize

    c = actor[0]
    out = synthesize((c.audio, c.sample_rate), model=tuned, style="actor", steps=3, sampler="ddim", parts=("face",))
    assert out.face.shape == (1, c.n_frames, 40, 3)


def test_closure_frames_are_weighted_from_phoneme_timings():
    clip = Clip("c", "s", 30.0, meta={"phonemes": [("hh", 0.0, 0.1), ("M", 0.1, 0.2), ("b", 0.5, 0.55)]})
    w = closure_weights(clip, 30, 5.0)
    assert np.nonzero(w == 5.0)[0].tolist() == [3, 4, 5, 15, 16]
    assert w.sum() == 25 + 5 * 5


def test_head_masks_cover_every_kind():
    masks = random_head_masks(400, 64, torch.Generator().manual_seed(0))
    known = masks.sum(1)
    assert (known == 0).any()                              # no mask
    assert ((known > 0) & (known <= 4)).any()              # sparse keyframes
    starts_known = masks[:, 0] & masks[:, -1] & (known < 64)
    assert starts_known.any()                              # in-between gap
    assert (masks[:, 0] & ~masks[:, -1]).any() and (~masks[:, 0] & masks[:, -1]).any()   # extrapolation


def test_vertex_count_mismatch_names_the_clip(tmp_path):
    clips = make_dataset(3, seconds=1.5)
    clips.append(make_clip(9, n_vertices=41, seconds=1.5))
    clips[-1].id = "odd-one"
    clips.append(make_clip(10, seconds=1.5))
    with pytest.raises(TopologyError, match="odd-one"):
        train(clips, tmp_path, _cfg(steps=1), progress=False)


def test_checkpoints_carry_the_training_data_box_and_fine_tuning_keeps_it(tmp_path):
    from difface_usd.engine import training as tr
    from difface_usd.engine.audio import get_encoder

    clips = make_dataset(3, seconds=1.5)
    path = train(clips, tmp_path / "base", _cfg(steps=2), progress=False)
    model, config, extra = load_model(path)
    train_clips, _ = tr._split(clips)
    data = tr.prepare_clips(train_clips, "face", get_encoder("logmel"), config["normalisation"], [], 5.0)
    targets = torch.cat([c.target for c in data])
    low, high = extra["bounds.x0_low"], extra["bounds.x0_high"]
    assert low.shape == high.shape == (targets.shape[1],)
    assert (low < targets.amin(0)).all() and (high > targets.amax(0)).all()
    u = targets @ model.encoder.weight.detach().T
    assert (extra["bounds.u0_low"] < u.amin(0)).all() and (extra["bounds.u0_high"] > u.amax(0)).all()
    actor = [make_clip(40 + i, subject="actor", seconds=1.5) for i in range(2)]
    tuned = train(actor, tmp_path / "tuned", _cfg(steps=2, init=str(path), new_style="actor"), progress=False)
    tuned_extra = load_model(tuned)[2]
    assert (tuned_extra["bounds.x0_low"] <= low).all() and (tuned_extra["bounds.x0_high"] >= high).all()
    head = load_model(train(clips, tmp_path / "head", _cfg("head", steps=2), progress=False))[2]
    assert head["bounds.x0_low"].shape == (3,) and "bounds.u0_low" not in head


def test_short_clips_do_not_shorten_every_window():
    """One short clip used to set the window of every batch (the first shipped head model trained
    on 19-frame windows for a 288-frame setting): now only batches it starts are that short."""
    from difface_usd.engine.training import PreparedClip, draw_batch

    def clip(n):
        return PreparedClip(f"c{n}", torch.zeros(n, 2), torch.zeros(n, 3), torch.ones(n), -1)

    clips = [clip(20)] + [clip(300) for _ in range(9)]
    gen = torch.Generator().manual_seed(0)
    windows = [draw_batch(clips, 288, 4, gen)["target"].shape[1] for _ in range(50)]
    assert set(windows) == {20, 288}
    assert windows.count(288) > 35                          # about 9 in 10 batches start on a long clip
    long_only = [draw_batch(clips[1:], 288, 4, gen)["target"].shape for _ in range(3)]
    assert long_only == [(4, 288, 3)] * 3
