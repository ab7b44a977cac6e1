"""The viseme table: canonical phone -> ARKit blendshape targets and coarticulation dominance.

``alpha`` is how strongly a phone imposes its shape on its neighbours' time (Cohen-Massaro
dominance magnitude): lip consonants are stubborn, velars and /h/ take the shape of what is
around them. ``spread`` scales how far that dominance reaches before and after the phone.
Paired shapes (``mouthSmile``, ``mouthPress``, ...) are written once; the rig splits them into
Left/Right with the actor's asymmetry.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Viseme:
    targets: dict[str, float]
    alpha: float = 1.0
    spread: float = 1.0
    closure: bool = False        # bilabial: lips must meet, whatever the neighbours do
    group: str = ""


def _v(targets, alpha=1.0, spread=1.0, closure=False, group=""):
    return Viseme(targets, alpha, spread, closure, group)


def _OPEN(jaw: float, lower: float = 0.0, upper: float = 0.0) -> dict[str, float]:
    return {"jawOpen": jaw, "mouthLowerDown": lower, "mouthUpperUp": upper}

VISEMES: dict[str, Viseme] = {
    # open vowels: the jaw carries them
    "aa": _v({**_OPEN(0.50, 0.25, 0.10)}, group="open"),
    "ae": _v({**_OPEN(0.42, 0.25, 0.15), "mouthStretch": 0.15}, group="open"),
    "ah": _v({**_OPEN(0.34, 0.15)}, group="open"),
    "ao": _v({**_OPEN(0.42, 0.15), "mouthFunnel": 0.20}, group="open"),
    "aw": _v({**_OPEN(0.42, 0.20), "mouthFunnel": 0.15, "mouthPucker": 0.15}, group="open"),
    "ay": _v({**_OPEN(0.40, 0.20), "mouthStretch": 0.10}, group="open"),
    # mid / close front vowels: spread lips
    "eh": _v({**_OPEN(0.28, 0.15), "mouthStretch": 0.20}, group="front"),
    "ey": _v({**_OPEN(0.24, 0.10), "mouthStretch": 0.25, "mouthSmile": 0.10}, group="front"),
    "ih": _v({**_OPEN(0.18, 0.10), "mouthStretch": 0.25}, group="front"),
    "iy": _v({**_OPEN(0.12, 0.05), "mouthStretch": 0.35, "mouthSmile": 0.15}, group="front"),
    "ax": _v({**_OPEN(0.22, 0.10)}, alpha=0.6, group="neutral"),
    "er": _v({**_OPEN(0.18), "mouthPucker": 0.20, "mouthFunnel": 0.20}, group="rounded"),
    # rounded vowels and glides
    "ow": _v({**_OPEN(0.26), "mouthPucker": 0.35, "mouthFunnel": 0.35}, alpha=1.3, group="rounded"),
    "oy": _v({**_OPEN(0.28), "mouthPucker": 0.30, "mouthFunnel": 0.25}, alpha=1.2, group="rounded"),
    "uh": _v({**_OPEN(0.16), "mouthFunnel": 0.35, "mouthPucker": 0.20}, alpha=1.2, group="rounded"),
    "uw": _v({**_OPEN(0.10), "mouthPucker": 0.65, "mouthFunnel": 0.25}, alpha=1.6, spread=1.4, group="rounded"),
    "w": _v({**_OPEN(0.05), "mouthPucker": 0.75, "mouthFunnel": 0.20}, alpha=2.5, spread=1.3, group="rounded"),
    "r": _v({**_OPEN(0.10), "mouthPucker": 0.30, "mouthFunnel": 0.25}, alpha=1.0, group="rounded"),
    "y": _v({**_OPEN(0.08), "mouthStretch": 0.30}, alpha=0.8, group="front"),
    # lips
    "p": _v({"jawOpen": 0.03, "mouthClose": 0.03, "mouthPress": 0.35}, alpha=6.0, spread=0.6, closure=True, group="bilabial"),
    "b": _v({"jawOpen": 0.03, "mouthClose": 0.03, "mouthPress": 0.25}, alpha=6.0, spread=0.6, closure=True, group="bilabial"),
    "m": _v({"jawOpen": 0.03, "mouthClose": 0.03, "mouthPress": 0.20}, alpha=6.0, spread=0.6, closure=True, group="bilabial"),
    "f": _v({"jawOpen": 0.06, "mouthRollLower": 0.55, "mouthUpperUp": 0.25, "mouthShrugUpper": 0.1},
            alpha=4.0, spread=0.7, group="labiodental"),
    "v": _v({"jawOpen": 0.06, "mouthRollLower": 0.50, "mouthUpperUp": 0.22, "mouthShrugUpper": 0.1},
            alpha=4.0, spread=0.7, group="labiodental"),
    # tongue and teeth
    "th": _v({"jawOpen": 0.12, "tongueOut": 0.35, "mouthLowerDown": 0.10}, alpha=1.5, group="dental"),
    "dh": _v({"jawOpen": 0.10, "tongueOut": 0.25, "mouthLowerDown": 0.10}, alpha=1.2, group="dental"),
    "l": _v({"jawOpen": 0.15, "tongueOut": 0.12}, alpha=0.8, group="alveolar"),
    "t": _v({"jawOpen": 0.10, "mouthLowerDown": 0.08}, alpha=0.7, group="alveolar"),
    "d": _v({"jawOpen": 0.10, "mouthLowerDown": 0.08}, alpha=0.7, group="alveolar"),
    "n": _v({"jawOpen": 0.10}, alpha=0.6, group="alveolar"),
    "s": _v({"jawOpen": 0.05, "mouthStretch": 0.20}, alpha=1.3, group="sibilant"),
    "z": _v({"jawOpen": 0.05, "mouthStretch": 0.18}, alpha=1.2, group="sibilant"),
    "sh": _v({"jawOpen": 0.08, "mouthFunnel": 0.45, "mouthPucker": 0.15}, alpha=1.6, group="postalveolar"),
    "zh": _v({"jawOpen": 0.08, "mouthFunnel": 0.40, "mouthPucker": 0.15}, alpha=1.5, group="postalveolar"),
    "ch": _v({"jawOpen": 0.08, "mouthFunnel": 0.40, "mouthPucker": 0.15}, alpha=1.6, group="postalveolar"),
    "jh": _v({"jawOpen": 0.08, "mouthFunnel": 0.40, "mouthPucker": 0.12}, alpha=1.5, group="postalveolar"),
    "k": _v({"jawOpen": 0.15}, alpha=0.35, spread=1.2, group="velar"),
    "g": _v({"jawOpen": 0.15}, alpha=0.35, spread=1.2, group="velar"),
    "ng": _v({"jawOpen": 0.12}, alpha=0.35, spread=1.2, group="velar"),
    "hh": _v({"jawOpen": 0.18}, alpha=0.2, spread=1.2, group="glottal"),
    "sil": _v({}, alpha=0.5, spread=1.2, group="silence"),
}

BILABIALS = frozenset(p for p, v in VISEMES.items() if v.closure)
