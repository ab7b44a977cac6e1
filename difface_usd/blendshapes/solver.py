"""Per-frame bounded least squares: blendshape weights in [0, 1] that reproduce a point cache.

For targets ``B`` (offsets, [K, V, 3]) and rest points ``r``, frame ``x`` gets the weights ``w``
minimising ``|B^T w - (x - r)|^2 + ridge |w|^2 + sparsity sum(w)`` with ``0 <= w <= 1``. Only the
vertices some target moves enter (the residual elsewhere does not depend on ``w``), so the whole
fit reduces to the K x K normal matrix, computed once, and one K-vector per frame.

The box-constrained K x K problems are solved for all frames at once by a primal-dual active-set
(semismooth Newton) iteration: guess which weights sit at 0 or 1, solve the free ones exactly
(one batched ``numpy.linalg.solve``), update the guess from the gradient, repeat until no frame's
guess changes (typically 2-5 rounds). A frame that has not settled after ``max_rounds`` is
solved by ``scipy.optimize.lsq_linear`` instead, so every answer is the exact minimiser.

There is no temporal smoothness term on purpose: the ridge makes the problem strongly convex, so
the weights are a Lipschitz-continuous function of the points and are as smooth as the motion
they fit; a temporal penalty would only blur short events such as bilabial closures.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import lsq_linear

MM = 1000.0


@dataclass(frozen=True)
class SolverConfig:
    """Priors, relative to the mean squared norm of one target over the fitted vertices."""

    ridge: float = 1e-5          # pull toward 0: keeps the normal matrix well conditioned
    sparsity: float = 1e-5       # L1 (a weight is never negative): tiny weights become exactly 0
    max_rounds: int = 25         # active-set rounds before the exact fallback
    chunk: int = 1024            # frames per batch (bounds memory for long lines)


@dataclass(frozen=True)
class FitError:
    """How far re-posed weights land from the points they were fitted to, in mm."""

    mean_mm: float
    max_mm: float

    def as_dict(self) -> dict:
        return {"meanMm": round(self.mean_mm, 5), "maxMm": round(self.max_mm, 5)}


class WeightSolver:
    """Fit weights of ``basis`` [K, V, 3] offsets around ``rest`` [V, 3] to point caches."""

    def __init__(self, basis: np.ndarray, rest: np.ndarray, config: SolverConfig = SolverConfig()):
        basis = np.asarray(basis, dtype=np.float64)
        rest = np.asarray(rest, dtype=np.float64)
        if basis.ndim != 3 or basis.shape[1:] != rest.shape or rest.shape[-1] != 3:
            raise ValueError(f"basis {basis.shape} and rest {rest.shape} must be [K, V, 3] and [V, 3]")
        if not (np.isfinite(basis).all() and np.isfinite(rest).all()):
            raise ValueError("basis and rest must be finite")
        self.config = config
        self.basis = basis.astype(np.float32)
        self.rest = rest.astype(np.float32)
        self.region = np.nonzero(np.abs(basis).sum(axis=(0, 2)) > 0)[0]      # vertices some target moves
        self._b = basis[:, self.region].reshape(len(basis), -1).T              # [3R, K]
        gram = self._b.T @ self._b
        scale = float(np.trace(gram)) / max(len(basis), 1) or 1.0
        self._gram = gram + config.ridge * scale * np.eye(len(basis))
        self._shift = config.sparsity * scale
        # Projection over all vertices (zero rows outside the region): a reshape, no gather per frame.
        self._project = self.basis.reshape(len(basis), -1).T.copy()             # [3V, K] float32
        self._chol = np.linalg.cholesky(self._gram)

    @property
    def n_targets(self) -> int:
        return len(self.basis)

    def solve(self, points: np.ndarray) -> np.ndarray:
        """Weights [..., K] float32 in [0, 1] for ``points`` [..., V, 3]."""
        points = np.asarray(points)
        if points.shape[-2:] != self.rest.shape:
            raise ValueError(f"points {points.shape} do not match the rest pose {self.rest.shape}")
        lead = points.shape[:-2]
        flat = points.reshape(-1, *self.rest.shape)
        out = np.empty((len(flat), self.n_targets), np.float32)
        for start in range(0, len(flat), self.config.chunk):
            block = flat[start:start + self.config.chunk]
            disp = (block.astype(np.float32, copy=False) - self.rest).reshape(len(block), -1)
            rhs = (disp @ self._project).astype(np.float64) - self._shift
            out[start:start + len(block)] = self._box_qp(rhs)
        return out.reshape(*lead, self.n_targets)

    def pose(self, weights: np.ndarray) -> np.ndarray:
        """Points [..., V, 3] for weights [..., K]: rest + weights @ basis."""
        weights = np.asarray(weights, dtype=np.float32)
        flat = weights @ self.basis.reshape(self.n_targets, -1)
        return self.rest + flat.reshape(*weights.shape[:-1], *self.rest.shape)

    # -- the box-constrained QP: min 0.5 w'Gw - c'w, 0 <= w <= 1, one row of c per frame ----------

    def _box_qp(self, rhs: np.ndarray) -> np.ndarray:
        gram, k = self._gram, self.n_targets
        w = np.clip(self._unconstrained(rhs), 0.0, 1.0)
        lower, upper = w <= 0.0, w >= 1.0
        todo = np.arange(len(rhs))
        sigma = 1.0 / float(np.mean(np.diag(gram)))
        for _ in range(self.config.max_rounds):
            if not len(todo):
                break
            lo, hi, c = lower[todo], upper[todo], rhs[todo]
            free = ~(lo | hi)
            fixed = hi.astype(np.float64)                                   # 1 where held at the top
            system = np.where(free[:, :, None] & free[:, None, :], gram, 0.0)
            system[:, np.arange(k), np.arange(k)] += ~free                  # identity rows for held weights
            b = np.where(free, c - fixed @ gram, fixed)
            sol = np.linalg.solve(system, b[..., None])[..., 0]
            w[todo] = sol
            step = sol - sigma * (sol @ gram - c)                           # projected-gradient test
            new_lo, new_hi = step < 0.0, step > 1.0
            same = (new_lo == lo).all(axis=1) & (new_hi == hi).all(axis=1)
            lower[todo], upper[todo] = new_lo, new_hi
            todo = todo[~same]
        for frame in todo:                                                 # rare: exact fallback
            w[frame] = self._exact(rhs[frame])
        return np.clip(w, 0.0, 1.0)

    def _unconstrained(self, rhs: np.ndarray) -> np.ndarray:
        from scipy.linalg import cho_solve

        return cho_solve((self._chol, True), rhs.T).T

    def _exact(self, rhs: np.ndarray) -> np.ndarray:
        # 0.5 w'Gw - c'w = 0.5 |L'w - L^-1 c|^2 + const for G = L L'
        target = np.linalg.solve(self._chol, rhs)
        return lsq_linear(self._chol.T, target, bounds=(0.0, 1.0), method="bvls").x


def fit_error(solver: WeightSolver, points: np.ndarray, weights: np.ndarray, vertices=None,
              chunk: int = 256) -> FitError:
    """Per-vertex distance between ``points`` and ``solver.pose(weights)`` over ``vertices`` (all by
    default), in chunks of frames so a long multi-take line needs little memory."""
    sel = slice(None) if vertices is None else np.asarray(vertices)
    flat_p = np.asarray(points).reshape(-1, *solver.rest.shape)
    flat_w = np.asarray(weights).reshape(-1, solver.n_targets)
    total, count, worst = 0.0, 0, 0.0
    for start in range(0, len(flat_p), chunk):
        posed = solver.pose(flat_w[start:start + chunk])[:, sel]
        # float32 is plenty: positions near 1 m carry ~1e-4 mm of rounding
        dist = np.linalg.norm(flat_p[start:start + chunk, sel].astype(np.float32) - posed, axis=-1) * MM
        total, count, worst = total + float(dist.sum(dtype=np.float64)), count + dist.size, max(worst, float(dist.max()))
    return FitError(total / max(count, 1), worst)
