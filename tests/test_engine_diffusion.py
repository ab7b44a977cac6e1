"""Noise schedule and schedulers: closed-form coefficients and sampling a known distribution."""
import numpy as np
import pytest
import torch


from difface_usd.engine.diffusion import DDIMScheduler, DDPMScheduler, NoiseSchedule, make_scheduler


def test_linear_schedule_scaled_like_guided_diffusion():
    s = NoiseSchedule(500)
    assert s.betas[0] == pytest.approx(2e-4) and s.betas[-1] == pytest.approx(0.04)
    assert len(s.betas) == 500 and np.all(np.diff(s.alphas_cumprod) < 0)


def test_full_ddpm_step_is_the_gaussian_posterior():
    sch = NoiseSchedule(500)
    steps = DDPMScheduler(sch).set_timesteps(500)
    assert [st.t for st in steps] == list(range(499, -1, -1))
    ab = sch.alphas_cumprod
    for st in steps[:-1]:
        t = st.t
        beta = sch.betas[t]
        assert st.c_x0 == pytest.approx(np.sqrt(ab[t - 1]) * beta / (1 - ab[t]), rel=1e-9)
        assert st.c_xt == pytest.approx(np.sqrt(1 - beta) * (1 - ab[t - 1]) / (1 - ab[t]), rel=1e-9)
        assert st.sigma ** 2 == pytest.approx(beta * (1 - ab[t - 1]) / (1 - ab[t]), rel=1e-9)
    last = steps[-1]
    assert (last.t, last.c_x0, last.c_xt, last.sigma) == (0, 1.0, 0.0, 0.0)


@pytest.mark.parametrize("n", [1, 7, 25, 50, 500])
def test_respacing_any_step_count(n):
    steps = DDIMScheduler(NoiseSchedule(500)).set_timesteps(n)
    ts = [s.t for s in steps]
    assert len(ts) == n and ts[0] == 499 and ts[-1] == (0 if n > 1 else 499) and ts == sorted(ts, reverse=True)
    assert all(s.sigma == 0.0 for s in steps)


def test_unknown_sampler_and_bad_step_count():
    with pytest.raises(ValueError, match="unknown sampler"):
        make_scheduler("euler", NoiseSchedule(10))
    with pytest.raises(ValueError):
        DDPMScheduler(NoiseSchedule(10)).set_timesteps(11)


@pytest.mark.parametrize("name,n,tol", [("ddpm", 500, 0.04), ("ddim", 100, 0.04), ("ddim", 500, 0.01)])
def test_sampling_a_known_gaussian(name, n, tol):
    """With the exact posterior-mean denoiser of N(mu, sd^2) data the samplers must return that
    distribution. Fixed-small variance makes DDPM slightly under-dispersed at finite steps
    (measured: std -2.5% at 500 steps), so its tolerance is wider than DDIM's."""
    mu, sd = 0.7, 0.3
    sch = NoiseSchedule(500)
    gen = torch.Generator().manual_seed(0)
    x = torch.randn(20000, dtype=torch.float64, generator=gen)
    for st in make_scheduler(name, sch).set_timesteps(n):
        a, s = sch.q_coefficients(np.array(st.t))
        x0 = mu + a * sd ** 2 / (a ** 2 * sd ** 2 + s ** 2) * (x - a * mu)
        x = st.c_x0 * x0 + st.c_xt * x + st.sigma * torch.randn(x.shape, dtype=torch.float64, generator=gen)
    assert float(x.mean()) == pytest.approx(mu, abs=0.01)
    assert float(x.std()) == pytest.approx(sd, rel=tol)
