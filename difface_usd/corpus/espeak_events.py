"""Child process: speak one utterance with libespeak-ng (ctypes) and print its phoneme events.

Usage: python -m difface_usd.corpus.espeak_events VOICE RATE_WPM PITCH_0_99 TEXT OUT.wav
Prints a JSON list of [mnemonic, start_seconds]. GPL espeak-ng is only ever loaded here.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import json
import sys
import wave

_PHONEME_EVENT, _SYNCHRONOUS, _INIT_PHONEME_EVENTS, _RATE, _PITCH = 7, 2, 0x0001, 1, 3


class _EventId(ctypes.Union):
    _fields_ = [("number", ctypes.c_int), ("name", ctypes.c_char_p), ("string", ctypes.c_char * 8)]


class _Event(ctypes.Structure):
    _fields_ = [("type", ctypes.c_int), ("unique_identifier", ctypes.c_uint), ("text_position", ctypes.c_int),
                ("length", ctypes.c_int), ("audio_position", ctypes.c_int), ("sample", ctypes.c_int),
                ("user_data", ctypes.c_void_p), ("id", _EventId)]


_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_short), ctypes.c_int, ctypes.POINTER(_Event))


def main(voice: str, rate: int, pitch: int, text: str, out: str) -> int:
    name = ctypes.util.find_library("espeak-ng") or "libespeak-ng.so.1"
    try:
        lib = ctypes.CDLL(name)
    except OSError:
        print(f"{name}: libespeak-ng not installed (apt-get install espeak-ng)", file=sys.stderr)
        return 1
    sample_rate = lib.espeak_Initialize(_SYNCHRONOUS, 0, None, _INIT_PHONEME_EVENTS)
    if lib.espeak_SetVoiceByName(voice.encode()) != 0:
        print(f"espeak-ng: unknown voice {voice!r}", file=sys.stderr)
        return 1
    lib.espeak_SetParameter(_RATE, rate, 0)
    lib.espeak_SetParameter(_PITCH, pitch, 0)
    samples = bytearray()
    events: list[tuple[str, float]] = []

    @_CALLBACK
    def collect(wav, n, event):
        if n > 0:
            samples.extend(ctypes.string_at(wav, n * 2))
        i = 0
        while event[i].type != 0:
            if event[i].type == _PHONEME_EVENT:
                events.append((event[i].id.string.decode("utf-8", "replace"), event[i].audio_position / 1000.0))
            i += 1
        return 0

    lib.espeak_SetSynthCallback(collect)
    data = text.encode("utf-8")
    lib.espeak_Synth(data, len(data) + 1, 0, 1, 0, 1, None, None)
    lib.espeak_Synchronize()
    with wave.open(out, "wb") as handle:
        handle.setnchannels(1)
        handle.setsampwidth(2)
        handle.setframerate(sample_rate)
        handle.writeframes(bytes(samples))
    print(json.dumps(events))
    return 0


if __name__ == "__main__":
    voice, rate, pitch, text, out = sys.argv[1:6]
    sys.exit(main(voice, int(rate), int(pitch), text, out))
