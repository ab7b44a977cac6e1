"""The numbers a user may give, and the check every one passes where it is read.

One table for both doors: an authored schema property (named by its prim and attribute) and a
command-line flag or ``process_stage`` keyword (named by its flag). NaN and infinity are refused
everywhere: a NaN guidance scale once came out as a result layer of NaN points. numpy only, so
the engine side, the stage side and the CLI can all use it.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from difface_usd.errors import DiffaceError, StageError


@dataclass(frozen=True)
class Limit:
    low: float
    high: float
    integer: bool = False
    what: str = "value"


# Upper bounds are generous sanity bounds, not taste: they stop a typo from asking for a
# terabyte of takes or a seed torch cannot take.
LIMITS = {
    "guidance": Limit(0.0, 20.0, what="guidance scale"),
    "seed": Limit(0, 2**32 - 1, integer=True, what="seed"),
    "samples": Limit(1, 64, integer=True, what="number of takes"),
    "steps": Limit(0, 10_000, integer=True, what="number of denoising steps (0 = the model's own)"),
    # a stage's frame rate: every frame of the shot becomes a time sample of the result
    "timeCodesPerSecond": Limit(1.0, 1000.0, what="frame rate"),
    "frames": Limit(1, 1_000_000, integer=True, what="number of shot frames"),
}
FLAGS = {name: f"--{name}" for name in ("guidance", "seed", "samples", "steps")}


def check_number(value, limit: Limit, where: str, error: type[DiffaceError] = StageError):
    """``value`` as float (int for integer limits) when finite and inside ``limit``, else ``error``."""
    try:
        number = float(value)
    except (TypeError, ValueError):
        raise error(f"{where}: {value!r} is not a number") from None
    if not math.isfinite(number):
        raise error(f"{where}: the {limit.what} must be a finite number, got {value!r}")
    if limit.integer and number != int(number):
        raise error(f"{where}: the {limit.what} must be a whole number, got {value!r}")
    if not limit.low <= number <= limit.high:
        low, high = (int(limit.low), int(limit.high)) if limit.integer else (f"{limit.low:g}", f"{limit.high:g}")
        raise error(f"{where}: the {limit.what} must lie between {low} and {high}, got {value!r}")
    return int(value) if limit.integer else number


def check_overrides(**overrides) -> None:
    """Refuse out-of-range per-run overrides (``guidance=``, ``--guidance``, ...) before any work,
    like the authored values they replace (a sampler against the schema's allowedTokens)."""
    for name, value in overrides.items():
        if value is not None and name in FLAGS:
            check_number(value, LIMITS[name], FLAGS[name])
    if overrides.get("sampler") is not None:
        from difface_usd.stage import names
        from difface_usd.stage.tokens import check_token

        check_token(overrides["sampler"], schema=names.SAMPLING_API, prop=names.SAMPLER, where="--sampler")


def check_finite(values, where: str, what: str, error: type[DiffaceError] = StageError) -> np.ndarray:
    """``values`` as an array when every entry is finite, else ``error`` naming ``where``."""
    array = np.asarray(values, dtype=np.float64) if values is not None else np.zeros(0)
    if not np.all(np.isfinite(array)):
        bad = int(np.count_nonzero(~np.isfinite(array)))
        raise error(f"{where}: {what} holds {bad} NaN or infinite value(s)")
    return array
