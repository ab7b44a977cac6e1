"""pocketsphinx forced alignment: an engine-independent check of (and fallback for) TTS phone times."""
from __future__ import annotations

import re

import numpy as np

from difface_usd.corpus.phonemes import from_arpabet
from difface_usd.corpus.tts import Phone, merge_phone

FRAME_S = 0.01   # pocketsphinx works in 10 ms frames


def _words(text: str) -> str:
    return " ".join(re.findall(r"[a-z']+", text.lower()))


# Beams tried in turn: the default prunes the path away for some low or fast espeak-ng voices
# (about one clip in four); wider beams recover most of them at a few times the cost.
BEAMS = ({}, {"beam": 1e-80, "wbeam": 1e-60}, {"beam": 1e-120, "wbeam": 1e-100, "pbeam": 1e-100})


def force_align(audio_16k: np.ndarray, text: str) -> list[Phone] | None:
    """Phones of ``text`` aligned to 16 kHz audio, or ``None`` when no beam finds a path."""
    raw = (np.clip(audio_16k, -1.0, 1.0) * 32767).astype("<i2").tobytes()
    for beams in BEAMS:
        phones = _align(raw, text, beams)
        if phones:
            return phones
    return None


def _align(raw: bytes, text: str, beams: dict) -> list[Phone] | None:
    from pocketsphinx import Decoder   # dataset-generation dependency only

    decoder = Decoder(samprate=16000, bestpath=False, loglevel="FATAL", **beams)
    decoder.set_align_text(_words(text))
    decoder.start_utt()
    decoder.process_raw(raw, full_utt=True)
    decoder.end_utt()
    try:   # the phone-level pass needs a word path; pocketsphinx raises when there is none
        decoder.set_alignment()
        decoder.start_utt()
        decoder.process_raw(raw, full_utt=True)
        decoder.end_utt()
        alignment = decoder.get_alignment()
    except RuntimeError:
        return None
    if alignment is None:
        return None
    phones: list[Phone] = []
    for word in alignment:
        for phone in word:
            label = from_arpabet(phone.name) or "sil"
            merge_phone(phones, label, phone.start * FRAME_S, (phone.start + phone.duration) * FRAME_S)
    return phones or None


def boundary_agreement(reference: list[Phone], other: list[Phone]) -> dict:
    """Match the two phone strings (difflib) and compare start times of matched non-silent phones."""
    import difflib

    def key(label: str) -> str:      # dictionaries disagree on schwa spelling
        return "ah" if label == "ax" else label

    a = [key(p[0]) for p in reference]
    b = [key(p[0]) for p in other]
    matcher = difflib.SequenceMatcher(a=a, b=b, autojunk=False)
    diffs = []
    for block in matcher.get_matching_blocks():
        for k in range(block.size):
            ra, ob = reference[block.a + k], other[block.b + k]
            if ra[0] != "sil":
                diffs.append(abs(ra[1] - ob[1]))
    spoken = sum(1 for p in reference if p[0] != "sil")
    diffs = np.array(diffs) if diffs else np.array([np.nan])
    return {"matched": int(np.isfinite(diffs).sum()), "phones": spoken,
            "median_ms": float(np.nanmedian(diffs) * 1000), "within_30ms": float(np.nanmean(diffs <= 0.03))}


def pad_silence(phones: list[Phone], duration: float) -> list[Phone]:
    """Cover [0, duration] exactly: silence before the first and after the last aligned phone."""
    inside = [(label, start, min(end, duration)) for label, start, end in phones if start < duration]
    out: list[Phone] = []
    if not inside or inside[0][1] > 0:
        out.append(("sil", 0.0, inside[0][1] if inside else duration))
    for label, start, end in inside:
        merge_phone(out, label, out[-1][2] if out else start, end)
    if out[-1][2] < duration:
        merge_phone(out, "sil", out[-1][2], duration)
    return out
