"""Blendshape weights from point caches and back (numpy/scipy only: no pxr, no torch).

``WeightSolver`` fits per-frame weights in [0, 1] of a fixed set of targets to generated points;
``names`` matches weight channels to a rig's target names; ``exports`` writes Live Link Face CSV
and JSON curves. Both the stage side and the engine side may import this package.
"""
from __future__ import annotations

from difface_usd.blendshapes.solver import FitError, SolverConfig, WeightSolver, fit_error

__all__ = ["FitError", "SolverConfig", "WeightSolver", "fit_error"]
