"""Per-actor speaking styles: one sentence, many plausible motions."""
from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class SpeakingStyle:
    amplitude: float = 1.0        # scales every articulation target
    jaw: float = 1.0              # extra scale on jawOpen (mumblers vs. over-articulators)
    anticipation_s: float = 0.07  # how early a phone's dominance rises (coarticulation lead)
    carryover_s: float = 0.05     # how long it lingers (lag)
    width: float = 1.0            # >1 spreads the lips more, rounds them less
    asymmetry: float = 0.0        # +: the left side moves more
    smile_bias: float = 0.0       # resting smile
    press_bias: float = 0.0       # extra lip press on closures and at rest
    visual_lead_s: float = 0.0    # motion ahead of the sound
    target_jitter: float = 0.10   # per-phone random variation of targets (log-normal sigma)
    blink_per_min: float = 15.0
    brow_activity: float = 0.5
    head_amplitude: float = 1.0   # scales nods and tilts
    head_drift: float = 1.0       # scales the slow wander

    @classmethod
    def sample(cls, rng: np.random.Generator) -> "SpeakingStyle":
        u = lambda lo, hi: float(rng.uniform(lo, hi))
        return cls(
            amplitude=u(0.9, 1.1), jaw=u(0.9, 1.1), anticipation_s=u(0.04, 0.11), carryover_s=u(0.03, 0.08),
            width=u(0.8, 1.25), asymmetry=u(-0.2, 0.2), smile_bias=u(0.0, 0.25), press_bias=u(0.0, 0.2),
            visual_lead_s=u(0.0, 0.03), target_jitter=u(0.05, 0.15), blink_per_min=u(8.0, 26.0),
            brow_activity=u(0.1, 1.0), head_amplitude=u(0.5, 1.6), head_drift=u(0.4, 1.5),
        )

    def to_dict(self) -> dict:
        return {k: round(v, 6) for k, v in asdict(self).items()}
