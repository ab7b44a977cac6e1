"""One phone set for every TTS engine: lower-case ARPAbet without stress, plus ``sil``.

flite and festival speak ARPAbet-like CMU phones already (``pau`` for pauses), pocketsphinx
aligns with upper-case ARPAbet, espeak-ng uses its own mnemonics; all land here.
"""
from __future__ import annotations

import re

ARPABET = (
    "aa", "ae", "ah", "ao", "aw", "ax", "ay", "eh", "er", "ey", "ih", "iy", "ow", "oy", "uh", "uw",
    "b", "ch", "d", "dh", "f", "g", "hh", "jh", "k", "l", "m", "n", "ng", "p", "r", "s", "sh",
    "t", "th", "v", "w", "y", "z", "zh", "sil",
)
_SILENCES = {"pau", "sil", "sp", "h#", "_", "_:", "_!", "||", "|", "#", "noise", "+nsn+", "+spn+"}
_ALIASES = {"axr": "er", "ix": "ih", "dx": "t", "el": "l", "em": "m", "en": "n", "nx": "n", "hv": "hh"}

# espeak-ng (en / en-us) mnemonics -> ARPAbet. Diphthongs and r-coloured vowels map to one
# phone whose viseme is closest; unknown marks fall back to silence (and are counted by the caller).
_ESPEAK = {
    "a": "ae", "a#": "ax", "aa": "aa", "A:": "aa", "A@": "aa", "aI": "ay", "aI@": "ay", "aI3": "ay",
    "aU": "aw", "aU@": "aw", "@": "ax", "@-": "ax", "@2": "ax", "@5": "ax", "@L": "l", "3": "er",
    "3:": "er", "e": "eh", "E": "eh", "e@": "eh", "eI": "ey", "i": "iy", "i:": "iy", "i@": "iy",
    "i@3": "iy", "I": "ih", "I#": "ih", "I2": "ih", "0": "aa", "O": "ao", "O:": "ao", "O@": "ao",
    "o@": "ao", "oU": "ow", "OI": "oy", "u": "uw", "u:": "uw", "U": "uh", "U@": "uh", "V": "ah",
    "b": "b", "d": "d", "D": "dh", "dZ": "jh", "f": "f", "g": "g", "h": "hh", "j": "y", "k": "k",
    "l": "l", "m": "m", "n": "n", "N": "ng", "p": "p", "r": "r", "r-": "r", "s": "s", "S": "sh",
    "t": "t", "t#": "t", "tS": "ch", "T": "th", "v": "v", "w": "w", "z": "z", "Z": "zh", "x": "k",
    "?": "t", "n-": "n", "l/": "l", "l/2": "l", "j/": "y", "w/": "w",
}


def from_arpabet(label: str) -> str | None:
    """flite / festival / pocketsphinx label -> canonical phone; ``None`` if not a phone."""
    label = re.sub(r"[0-9]$", "", label.strip().lower())
    if label in _SILENCES:
        return "sil"
    label = _ALIASES.get(label, label)
    return label if label in ARPABET else None


def from_espeak(label: str) -> str | None:
    """espeak-ng phoneme-event mnemonic -> canonical phone; ``None`` if unknown."""
    label = label.strip().lstrip("',%=")
    if label in _SILENCES or label == "":
        return "sil"
    return _ESPEAK.get(label)
