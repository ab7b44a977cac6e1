"""Denoiser shapes at odd lengths, zero-initialised decoder, time-aligned audio pooling."""
import pytest
import torch


from difface_usd.engine.models import FaceDenoiser, HeadDenoiser, build_model
from difface_usd.engine.models.blocks import AudioPyramid

A = 80  # logmel feature width


def _randomise_decoder(model):
    torch.nn.init.normal_(model.decoder.weight, std=0.1)
    return model


@pytest.mark.parametrize("frames", [17, 301, 1001])
def test_face_any_length(frames):
    torch.manual_seed(0)
    m = _randomise_decoder(FaceDenoiser(30, A))
    cond = m.condition(torch.randn(1, frames, A), frames)
    out = m(torch.randn(2, frames, 90), torch.tensor([10, 200]), cond)
    assert out.shape == (2, frames, 90) and torch.isfinite(out).all()


@pytest.mark.parametrize("frames", [17, 301, 1001])
def test_head_any_length_with_flags(frames):
    torch.manual_seed(0)
    m = _randomise_decoder(HeadDenoiser(A))
    cond = m.condition(torch.randn(1, frames, A), frames)
    mask = torch.zeros(2, frames, dtype=torch.bool)
    mask[:, ::5] = True
    out = m(torch.randn(2, frames, 3), torch.tensor([3]), cond, known=torch.randn(2, frames, 3), mask=mask)
    assert out.shape == (2, frames, 3) and torch.isfinite(out).all()


def test_head_sees_known_frames_and_flag():
    torch.manual_seed(0)
    m = HeadDenoiser(A)
    x = torch.randn(1, 16, 3)
    known = torch.randn(1, 16, 3)
    mask = torch.zeros(1, 16, dtype=torch.bool)
    mask[0, 4] = True
    inp = m.frame_input(x, known, mask)
    assert torch.equal(inp[0, 4, :3], known[0, 4]) and inp[0, 4, 3] == 1
    assert torch.equal(inp[0, 5, :3], x[0, 5]) and inp[0, 5, 3] == 0


def test_decoder_is_zero_initialised():
    m = FaceDenoiser(10, A)
    cond = m.condition(torch.randn(1, 20, A), 20)
    assert torch.count_nonzero(m(torch.randn(1, 20, 30), torch.tensor([5]), cond)) == 0


def test_audio_pooling_keeps_time_alignment():
    """A feature impulse at frame 12 must land at frame 6 of level 1 and frame 3 of level 2
    (the official reshape would scatter it across channels instead)."""
    pyr = AudioPyramid(1, 1, levels=2)
    with torch.no_grad():
        pyr.project.weight.fill_(1.0)
        pyr.project.bias.zero_()
    f = torch.zeros(1, 32, 1)
    f[0, 12, 0] = 1.0
    levels = pyr(f, 32).levels
    assert [int(lv[0, 0].argmax()) for lv in levels] == [12, 6, 3]


def test_output_does_not_depend_on_padding():
    """Frames before the replicate padding must not change when padding changes the length of the
    last window: outputs for 29 and 30 frames agree away from the end."""
    torch.manual_seed(0)
    m = _randomise_decoder(FaceDenoiser(5, A, channels=(16, 16, 16)))
    x = torch.randn(1, 30, 15)
    f = torch.randn(1, 30, A)
    t = torch.tensor([7])
    a = m(x, t, m.condition(f, 30))
    b = m(x[:, :29], t, m.condition(f[:, :29], 29))
    assert b.shape[1] == 29
    torch.testing.assert_close(a[:, :20], b[:, :20])


def test_build_model_round_trips_architecture():
    for m in (FaceDenoiser(12, A, n_styles=3), HeadDenoiser(A, channels=(32, 32))):
        assert build_model(m.architecture()).architecture() == m.architecture()
