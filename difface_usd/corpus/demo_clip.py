"""The bundled demo line: festival's CMU SLT voice (BSD-licensed), 16 kHz mono, with its phones.

``difface corpus demo-clip --out difface_usd/data/demo`` regenerates the committed files.
"""
from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import soundfile as sf

from difface_usd.audio_io import resample
from difface_usd.atomic import write_bytes
from difface_usd.corpus.format import SAMPLE_RATE
from difface_usd.corpus.tts import Voice, speak

DEMO_TEXT = "Hello there! My brother Bob builds wooden puppets by the river, and every morning they move their mouths."
DEMO_VOICE = Voice("festival", "voice_cmu_us_slt_arctic_hts")


def make_demo_clip(out: str | Path) -> dict:
    out = Path(out)
    speech = speak(DEMO_TEXT, DEMO_VOICE)
    audio = resample(speech.audio, speech.sample_rate, SAMPLE_RATE)
    audio = audio * np.float32(0.7 / max(1e-6, float(np.abs(audio).max())))   # -3 dBFS peak
    buffer = io.BytesIO()
    sf.write(buffer, audio, SAMPLE_RATE, subtype="PCM_16", format="WAV")
    write_bytes(out / "line.wav", buffer.getvalue(), make_parents=True)
    info = {"text": DEMO_TEXT, "voice": DEMO_VOICE.id, "sample_rate": SAMPLE_RATE,
            "duration": round(len(audio) / SAMPLE_RATE, 6),
            "phonemes": [[label, round(start, 4), round(end, 4)] for label, start, end in speech.phones],
            "made_by": "difface corpus demo-clip --out difface_usd/data/demo"}
    write_bytes(out / "line.json", (json.dumps(info, indent=1) + "\n").encode(), make_parents=True)
    write_bytes(out / "line.txt", (DEMO_TEXT + "\n").encode(), make_parents=True)
    return info
