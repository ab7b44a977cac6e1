"""The sampling loop: guidance limits are exact, seeds are bit-identical, face edits are exact."""
import pytest
import torch

from difface_usd.engine.diffusion import NoiseSchedule, make_scheduler
from difface_usd.engine.sampling import CHUNK_FRAMES, EditBlend, guided_features, sample
from helpers_engine import random_face_model

A = 80


def _setup(frames=45, seed=0):
    m = random_face_model()
    g = torch.Generator().manual_seed(seed)
    feats = torch.randn(1, frames, A, generator=g)
    x = torch.randn(2, frames, 60, generator=g)
    return m, m.condition(feats, frames), x


@torch.no_grad()
def test_guidance_zero_is_unconditional_and_one_is_conditional_exactly():
    m, cond, x = _setup()
    t = torch.tensor([123])
    h0 = m.encode_frames(x, t)
    uncond = m(x, t, m.condition(None, x.shape[1]))
    conditional = m(x, t, cond)
    assert not torch.equal(uncond, conditional)
    assert torch.equal(m.decode_frames(guided_features(m, h0, cond, 0.0, None)), uncond)
    assert torch.equal(m.decode_frames(guided_features(m, h0, cond, 1.0, None)), conditional)


@torch.no_grad()
@pytest.mark.parametrize("s", [0.5, 2.0])
def test_guidance_on_features_equals_guidance_on_outputs(s):
    """The decoder is affine, so guiding the 64-channel features and decoding once equals
    uncond + s * (cond - uncond) on the decoded outputs (both passes run as one batch)."""
    m, cond, x = _setup()
    t = torch.tensor([7])
    uncond = m(x, t, m.condition(None, x.shape[1]))
    conditional = m(x, t, cond)
    got = m.decode_frames(guided_features(m, m.encode_frames(x, t), cond, s, None))
    torch.testing.assert_close(got, uncond + s * (conditional - uncond), rtol=1e-5, atol=1e-6)


def _run(m, cond, guidance=0.5, seed=0, sampler="ddpm", steps=20, **kw):
    sch = make_scheduler(sampler, NoiseSchedule(500))
    return sample(m, cond, sch, steps=steps, samples=2, out_features=60, guidance=guidance,
                  generator=torch.Generator().manual_seed(seed), **kw)


def test_whole_sampler_s0_equals_null_condition_sampler():
    m, cond, _ = _setup()
    null = m.condition(None, cond.n_frames)
    assert torch.equal(_run(m, cond, guidance=0.0), _run(m, null, guidance=1.0))
    assert not torch.equal(_run(m, cond, guidance=0.5), _run(m, cond, guidance=0.0))


@pytest.mark.parametrize("sampler", ["ddpm", "ddim"])
def test_same_seed_is_bit_identical_and_seed_matters(sampler):
    m, cond, _ = _setup()
    a = _run(m, cond, sampler=sampler)
    assert torch.equal(a, _run(m, cond, sampler=sampler))
    assert not torch.equal(a, _run(m, cond, sampler=sampler, seed=1))


def test_long_clip_is_chunked_and_deterministic():
    frames = CHUNK_FRAMES + 77
    m, cond, _ = _setup(frames)
    a = _run(m, cond, steps=3)
    assert a.shape == (2, frames, 60) and torch.isfinite(a).all()
    assert torch.equal(a, _run(m, cond, steps=3))


@pytest.mark.parametrize("sampler", ["ddpm", "ddim"])
def test_face_edit_mask_is_exact_in_model_space(sampler):
    m, cond, _ = _setup()
    known = torch.randn(cond.n_frames, 60, generator=torch.Generator().manual_seed(5))
    mask = torch.zeros(cond.n_frames, dtype=torch.bool)
    mask[[0, 10, 11, 30]] = True
    out = _run(m, cond, sampler=sampler, known=known, mask=mask)
    assert torch.equal(out[:, mask], known[mask].expand(2, -1, -1))
    free = _run(m, cond, sampler=sampler)
    assert not torch.equal(out[:, ~mask], free[:, ~mask])   # the edit steers the other frames


@pytest.mark.parametrize("edited", [False, True, "blend"])
def test_encoder_space_sampler_matches_data_space_sampler(edited):
    """Tracking only W_e x_t is exact: from the same x_T, deterministic DDIM gives the same
    trajectory as updating the full-size x_t (to float rounding)."""
    m, cond, _ = _setup()
    x_T = torch.randn(2, cond.n_frames, 60, generator=torch.Generator().manual_seed(9))
    kw = {}
    if edited:
        kw["known"] = torch.randn(cond.n_frames, 60, generator=torch.Generator().manual_seed(5))
        kw["mask"] = torch.arange(cond.n_frames) % 7 == 0
        kw["blend_frames"] = 5.0 if edited == "blend" else 0.0
    enc = _run(m, cond, sampler="ddim", x_T=x_T, space="encoder", **kw)
    data = _run(m, cond, sampler="ddim", x_T=x_T, space="data", **kw)
    torch.testing.assert_close(enc, data, rtol=1e-4, atol=1e-4)
    assert enc.abs().mean() > 0.01   # a real signal, not two zeros


def test_encoder_space_noise_has_the_projected_covariance():
    """L eps must be distributed as W_e z: its sample covariance approaches W_e W_e^T."""
    from difface_usd.engine.sampling import noise_factor

    m = random_face_model(n_vertices=4)
    chol = noise_factor(m)
    eps = torch.randn(200000, chol.shape[0], generator=torch.Generator().manual_seed(0))
    cov = torch.cov((eps @ chol.T).T.double())
    target = m.encoder.weight.double() @ m.encoder.weight.double().T
    assert (cov - target).abs().max() < 0.03 * target.diagonal().mean()


def test_progress_is_reported_per_step():
    m, cond, _ = _setup()
    seen = []
    _run(m, cond, steps=5, progress=lambda d, n: seen.append((d, n)))
    assert seen == [(i, 5) for i in range(1, 6)]


def test_edit_blend_weights_are_continuous_local_and_exact_on_known_frames():
    mask = torch.zeros(100, dtype=torch.bool)
    mask[[10, 14, 60]] = True
    b = EditBlend(mask, radius=8)
    w_l, w_r = b.w_l[:, 0], b.w_r[:, 0]
    assert torch.equal(w_l[mask], torch.ones(3)) and torch.equal(w_r[mask], torch.zeros(3))
    assert (w_l + w_r <= 1 + 1e-6).all() and (w_l >= 0).all() and (w_r >= 0).all()
    assert w_l[:10].eq(0).all() and w_r[:3].eq(0).all() and w_r[3:10].gt(0).all()   # reaches 7 frames back
    assert w_l[30:52].eq(0).all() and w_r[30:52].eq(0).all()                        # a long gap: model's own
    assert w_l[68:].eq(0).all()
    # a short gap hands over from one keyframe to the next without a step
    per_frame = torch.stack([w_l, w_r], 1)
    assert (per_frame[11:14] - per_frame[10:13]).abs().max() < 0.55
    assert (w_l[61:69] - w_l[60:68]).abs().max() <= torch.pi / (2 * 8) + 1e-6
    assert torch.equal(EditBlend(mask, radius=0).w_l[~mask, 0], torch.zeros(97))


@pytest.mark.parametrize("space", ["encoder", "data"])
def test_blended_edits_stay_exact_and_remove_the_jump_at_keyframes(space):
    """A random model ignores the keyframes, so pasting leaves a jump next to each; the blend keeps
    the keyframes exact and makes the neighbours meet them."""
    m, cond, _ = _setup(frames=60)
    known = torch.randn(cond.n_frames, 60, generator=torch.Generator().manual_seed(5)) * 3
    mask = torch.arange(cond.n_frames) % 20 == 10
    keys = torch.nonzero(mask).squeeze(1)
    out = {r: _run(m, cond, sampler="ddim", known=known, mask=mask, blend_frames=r, space=space) for r in (0.0, 6.0)}
    for r, x in out.items():
        assert torch.equal(x[:, mask], known[mask].expand(2, -1, -1)), r
    jump = {r: (x[:, keys + 1] - x[:, keys]).abs().mean() for r, x in out.items()}
    assert jump[6.0] < 0.3 * jump[0.0]


def _box(m, lo, hi, u_lo=None, u_hi=None):
    d, c = 60, m.encoder.out_features
    out = {"bounds.x0_low": torch.full((d,), lo), "bounds.x0_high": torch.full((d,), hi)}
    if u_lo is not None:
        out.update({"bounds.u0_low": torch.full((c,), u_lo), "bounds.u0_high": torch.full((c,), u_hi)})
    return out


@pytest.mark.parametrize("space", ["encoder", "data"])
def test_bounds_that_are_never_reached_change_nothing(space):
    m, cond, _ = _setup()
    free = _run(m, cond, space=space)
    assert torch.equal(_run(m, cond, space=space, bounds=_box(m, -1e6, 1e6, -1e6, 1e6)), free)


@pytest.mark.parametrize("space", ["encoder", "data"])
def test_bounds_keep_the_prediction_in_the_box_but_known_frames_exact(space):
    m, cond, _ = _setup()
    known = torch.full((cond.n_frames, 60), 5.0)        # an edit may lie outside the data's box
    mask = torch.arange(cond.n_frames) == 20
    free = _run(m, cond, space=space)
    boxed = _run(m, cond, space=space, bounds=_box(m, -0.01, 0.01, -0.05, 0.05), known=known, mask=mask,
                 blend_frames=0.0)
    assert free[:, ~mask].abs().max() > 0.01                 # the box really bites
    assert boxed[:, ~mask].abs().max() <= 0.01 + 1e-7
    assert torch.equal(boxed[:, mask], known[mask].expand(2, -1, -1))
