"""Speech with phone timings from external TTS programs (flite, festival, espeak-ng).

These are corpus-generation tools only: the plugin never imports or runs them. flite and festival
run as subprocesses; espeak-ng's timings exist only as C-API events, so ``espeak_events`` drives
libespeak-ng through ctypes in a child process. Every engine returns canonical phones (``phonemes.py``) with
start/end seconds on the audio it returns.
"""
from __future__ import annotations

import json
import re
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import soundfile as sf

from difface_usd.corpus.phonemes import from_arpabet, from_espeak
from difface_usd.errors import DiffaceError


class TTSError(DiffaceError):
    """A TTS program is missing or failed."""


Phone = tuple[str, float, float]   # (canonical label, start_s, end_s)


@dataclass(frozen=True)
class Voice:
    """One synthetic speaker: engine, its voice name and delivery settings."""

    engine: str                # "flite" | "festival" | "espeak"
    name: str                  # flite: kal16/awb/rms/slt; festival: voice function; espeak: voice+variant
    rate: float = 1.0          # >1 = faster speech
    pitch: float = 0.0         # semitones relative to the voice's default (engines that support it)

    @property
    def id(self) -> str:
        name = re.sub(r"[^A-Za-z0-9]+", "", self.name.removeprefix("voice_"))
        return f"{self.engine}-{name}-r{self.rate:.2f}-p{self.pitch:+.1f}"


@dataclass
class Speech:
    audio: np.ndarray          # float32 mono
    sample_rate: int
    phones: list[Phone]
    unknown_labels: list[str] = field(default_factory=list)


def _run(cmd: list[str], what: str) -> subprocess.CompletedProcess:
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    except FileNotFoundError as exc:
        raise TTSError(f"{cmd[0]}: not installed (needed for {what})") from exc
    if done.returncode != 0:
        raise TTSError(f"{cmd[0]} failed for {what}: {done.stderr.strip()[:300]}")
    return done


def merge_phone(phones: list[Phone], label: str, start: float, end: float) -> None:
    """Append a phone; a silence right after a silence extends it instead."""
    if phones and label == "sil" and phones[-1][0] == "sil":
        phones[-1] = ("sil", phones[-1][1], end)
    else:
        phones.append((label, start, end))


def _from_end_times(labels_ends: list[tuple[str, float]], duration: float, to_phone) -> tuple[list[Phone], list[str]]:
    """(label, end) pairs -> (phone, start, end), clipped to the audio and covering all of it."""
    phones: list[Phone] = []
    unknown: list[str] = []
    start = 0.0
    for label, end in labels_ends:
        end = min(end, duration)
        phone = to_phone(label)
        if phone is None:            # a modifier or unknown mark: its time belongs to the phone before
            unknown.append(label)
            if phones and end > start:
                phones[-1] = (phones[-1][0], phones[-1][1], end)
                start = end
            continue
        if end > start:
            merge_phone(phones, phone, start, end)
            start = end
    if duration > start:
        merge_phone(phones, "sil", start, duration)
    return phones, unknown


def _read_wav(path: Path) -> tuple[np.ndarray, int]:
    audio, sr = sf.read(path, dtype="float32", always_2d=True)
    return audio.mean(axis=1), int(sr)


def flite(text: str, voice: Voice) -> Speech:
    """flite prints each phone's END time with ``-psdur``; the last one can overshoot the WAV (kal16)."""
    with tempfile.TemporaryDirectory() as tmp:
        wav = Path(tmp) / "out.wav"
        cmd = ["flite", "-voice", voice.name, "-psdur", "-t", text, "-o", str(wav),
               "--setf", f"duration_stretch={1.0 / voice.rate:.4f}"]
        if voice.pitch:
            base = {"slt": 160.0, "kal16": 105.0, "rms": 95.0, "awb": 110.0}.get(voice.name, 110.0)
            cmd += ["--setf", f"int_f0_target_mean={base * 2 ** (voice.pitch / 12):.1f}"]
        out = _run(cmd, f"voice {voice.name}").stdout
        audio, sr = _read_wav(wav)
    pairs = [(tok.rsplit(":", 1)[0], float(tok.rsplit(":", 1)[1])) for tok in out.split() if ":" in tok]
    phones, unknown = _from_end_times(pairs, len(audio) / sr, from_arpabet)
    return Speech(audio, sr, phones, unknown)


_FESTIVAL_SCRIPT = """({voice})
(Parameter.set 'Duration_Stretch {stretch:.4f})
(set! utt1 (Utterance Text "{text}"))
(utt.synth utt1)
(utt.save.wave utt1 "{wav}" 'riff)
(utt.save.segs utt1 "{segs}")
"""


def festival(text: str, voice: Voice) -> Speech:
    """festival's ``utt.save.segs`` writes xlabel lines ``end_time 100 phone``."""
    with tempfile.TemporaryDirectory() as tmp:
        wav, segs, scm = Path(tmp) / "out.wav", Path(tmp) / "out.segs", Path(tmp) / "run.scm"
        scm.write_text(_FESTIVAL_SCRIPT.format(voice=voice.name, stretch=1.0 / voice.rate,
                                               text=text.replace('"', ""), wav=wav, segs=segs))
        _run(["festival", "-b", str(scm)], f"voice {voice.name}")
        audio, sr = _read_wav(wav)
        pairs = []
        body = segs.read_text().split("#", 1)[-1]
        for line in body.strip().splitlines():
            fields = line.split()
            if len(fields) >= 3:
                pairs.append((fields[2], float(fields[0])))
    phones, unknown = _from_end_times(pairs, len(audio) / sr, from_arpabet)
    return Speech(audio, sr, phones, unknown)


def espeak(text: str, voice: Voice) -> Speech:
    """espeak-ng phoneme events give start times; each phone ends where the next starts.

    libespeak-ng carries state from one utterance to the next (the same text comes out a few
    samples different the second time), so every utterance runs in a fresh process.
    """
    with tempfile.TemporaryDirectory() as tmp:
        wav = Path(tmp) / "out.wav"
        done = _run([sys.executable, "-m", "difface_usd.corpus.espeak_events", voice.name,
                     str(int(round(175 * voice.rate))), str(int(np.clip(50 + 4 * voice.pitch, 0, 99))), text, str(wav)],
                    f"espeak-ng voice {voice.name}")
        audio, sr = _read_wav(wav)
    starts = [(label, float(t)) for label, t in json.loads(done.stdout)]
    duration = len(audio) / sr
    pairs = [(label, starts[i + 1][1] if i + 1 < len(starts) else duration) for i, (label, _) in enumerate(starts)]
    lead = [("_", starts[0][1])] if starts and starts[0][1] > 0 else []
    phones, unknown = _from_end_times(lead + pairs, duration, from_espeak)
    return Speech(audio, sr, phones, unknown)


ENGINES = {"flite": flite, "festival": festival, "espeak": espeak}


def speak(text: str, voice: Voice) -> Speech:
    return ENGINES[voice.engine](text, voice)
