"""Number-valued flags: click's FLOAT takes "nan" and "inf", which must never reach the library.

``Finite(low, high)`` refuses them, and numbers outside ``[low, high]``, with click's one usage
line. Flags whose values the library validates itself (process/synth sampling overrides, through
``difface_usd.limits``) keep plain types, so each range has one source.
"""
from __future__ import annotations

import math

import click


class Finite(click.ParamType):
    name = "number"

    def __init__(self, low: float | None = None, high: float | None = None, *, low_open: bool = False):
        self.low, self.high, self.low_open = low, high, low_open

    def convert(self, value, param, ctx):
        number = click.FLOAT.convert(value, param, ctx)
        if not math.isfinite(number):
            self.fail(f"{value!r} is not a finite number", param, ctx)
        too_low = self.low is not None and (number <= self.low if self.low_open else number < self.low)
        if too_low or (self.high is not None and number > self.high):
            low = "" if self.low is None else f"{'>' if self.low_open else '>='}{self.low:g}"
            high = "" if self.high is None else f"<={self.high:g}"
            self.fail(f"{number:g} is not in the range {' and '.join(p for p in (low, high) if p)}", param, ctx)
        return number
