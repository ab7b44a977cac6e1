"""Noise schedule and samplers (schedulers), kept apart from the networks and the loop.

A scheduler turns the model's x0 prediction at timestep ``t`` into ``x_{t_prev}``. Every sampler
here is the affine update ``x_prev = c_x0 * x0 + c_xt * x_t + sigma * noise`` with per-step
scalars, which lets the loop apply it in place, chunk by chunk. A new sampler is a new
scheduler class registered in ``SCHEDULERS``; the models never change.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class NoiseSchedule:
    """Linear betas scaled as in guided-diffusion: ``1000/N * [1e-4, 0.02]`` over N steps."""

    kind = "linear"       # the only beta schedule implemented
    prediction = "x0"     # what the denoisers predict; every scheduler here takes x0

    @classmethod
    def from_config(cls, diffusion: dict) -> "NoiseSchedule":
        """The schedule a checkpoint's ``diffusion`` block (``config()``) describes; ValueError
        for one this code does not implement."""
        n_steps, kind, prediction = (diffusion.get(k) for k in ("n_steps", "schedule", "prediction"))
        if kind != cls.kind or prediction != cls.prediction:
            raise ValueError(f"schedule {kind!r} predicting {prediction!r} is not supported "
                             f"(only {cls.kind!r} predicting {cls.prediction!r})")
        if not isinstance(n_steps, int) or isinstance(n_steps, bool) or n_steps < 1:
            raise ValueError(f"n_steps must be a whole number >= 1, got {n_steps!r}")
        return cls(n_steps)

    def config(self) -> dict:
        return {"n_steps": self.n_steps, "schedule": self.kind, "prediction": self.prediction}

    def __init__(self, n_steps: int = 500):
        scale = 1000.0 / n_steps
        self.n_steps = n_steps
        self.betas = np.linspace(scale * 1e-4, scale * 0.02, n_steps, dtype=np.float64)
        self.alphas_cumprod = np.cumprod(1.0 - self.betas)

    def q_coefficients(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(sqrt(abar_t), sqrt(1 - abar_t))`` for forward noising x_t = a x0 + b eps."""
        abar = self.alphas_cumprod[t]
        return np.sqrt(abar), np.sqrt(1.0 - abar)


@dataclass(frozen=True)
class Step:
    t: int          # timestep on the full schedule (what the model is told)
    c_x0: float
    c_xt: float
    sigma: float    # standard deviation of the added noise; 0 = deterministic


class Scheduler:
    """Base: respaces the schedule to ``n`` evenly spaced timesteps (guided-diffusion respacing)."""

    name = "base"

    def __init__(self, schedule: NoiseSchedule):
        self.schedule = schedule
        self.steps: list[Step] = []

    def set_timesteps(self, n: int) -> list[Step]:
        n_full = self.schedule.n_steps
        if not 1 <= n <= n_full:
            raise ValueError(f"steps must be between 1 and {n_full}, got {n}")
        ts = np.round(np.linspace(n_full - 1, 0, n)).astype(np.int64)  # distinct for n <= n_full
        abar = self.schedule.alphas_cumprod
        # The last step returns x0 itself (exactly), so edits under a mask hold to the bit.
        self.steps = [self._step(int(t), abar[t], abar[p]) if p >= 0 else Step(int(t), 1.0, 0.0, 0.0)
                      for t, p in zip(ts, list(ts[1:]) + [-1])]
        return self.steps

    def _step(self, t: int, abar_t: float, abar_prev: float) -> Step:
        raise NotImplementedError


class DDPMScheduler(Scheduler):
    """Ancestral sampling from the posterior q(x_prev | x_t, x0) with fixed-small variance."""

    name = "ddpm"

    def _step(self, t, abar_t, abar_prev):
        beta = 1.0 - abar_t / abar_prev  # the respaced chain's beta
        c_x0 = np.sqrt(abar_prev) * beta / (1.0 - abar_t)
        c_xt = np.sqrt(1.0 - beta) * (1.0 - abar_prev) / (1.0 - abar_t)
        var = beta * (1.0 - abar_prev) / (1.0 - abar_t)
        return Step(t, float(c_x0), float(c_xt), float(np.sqrt(var)))


class DDIMScheduler(Scheduler):
    """Deterministic DDIM (eta = 0): x_prev = sqrt(abar_prev) x0 + sqrt(1 - abar_prev) eps_hat."""

    name = "ddim"

    def _step(self, t, abar_t, abar_prev):
        c_xt = np.sqrt(1.0 - abar_prev) / np.sqrt(1.0 - abar_t)
        c_x0 = np.sqrt(abar_prev) - c_xt * np.sqrt(abar_t)
        return Step(t, float(c_x0), float(c_xt), 0.0)


SCHEDULERS: dict[str, type[Scheduler]] = {"ddpm": DDPMScheduler, "ddim": DDIMScheduler}


def make_scheduler(name: str, schedule: NoiseSchedule) -> Scheduler:
    try:
        return SCHEDULERS[name](schedule)
    except KeyError:
        raise ValueError(f"unknown sampler {name!r}; choose one of {sorted(SCHEDULERS)}") from None
