"""A continuous take of one corpus actor: sentences read one after another in the actor's voice,
with the face and head motion made over the whole recording (``motion.clip_motion``), as a
performance capture session records a minute of an actor. The corpus' clips are single sentences
of a few seconds, each with its own head wander; a take's head moves on without a cut.

For measuring personalisation (``scripts/model_card.py``, section ``head_personalisation``):
the sentences come from a seed no corpus build uses, so the take shares no sentence with the
corpus. TTS engines run as external programs (``corpus.tts``)."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from difface_usd.audio_io import resample
from difface_usd.corpus.format import SAMPLE_RATE
from difface_usd.corpus.motion import FPS, clip_motion
from difface_usd.corpus.sentences import generate_sentences
from difface_usd.corpus.style import SpeakingStyle
from difface_usd.corpus.tts import Voice, speak

TAKE_SEED = 0x7A4E        # the takes' sentences (no corpus build uses it)
PAUSE_S = 0.3             # silence between sentences


@dataclass(frozen=True)
class ActorTake:
    audio: np.ndarray         # float32 mono at SAMPLE_RATE
    weights: np.ndarray       # [F, 52] ARKit weights at FPS
    head: np.ndarray          # [F, 3] axis-angle radians at FPS
    sentences: int

    @property
    def seconds(self) -> float:
        return len(self.weights) / FPS


def continuous_take(voice: Voice, style: SpeakingStyle, *, seconds: float, seed: int) -> ActorTake:
    """At least ``seconds`` of sentences in ``voice``, joined with PAUSE_S of silence, and the
    actor's motion over the whole of it (``style``; ``seed`` draws sentences and motion)."""
    pieces, phones, at, texts = [], [], 0.0, generate_sentences(200, TAKE_SEED + seed)
    for text in texts:
        speech = speak(text, voice)
        audio = resample(speech.audio, speech.sample_rate, SAMPLE_RATE)
        phones += [(label, start + at, end + at) for label, start, end in speech.phones]
        pause = np.zeros(int(PAUSE_S * SAMPLE_RATE), np.float32)
        pieces += [audio.astype(np.float32), pause]
        at += (len(audio) + len(pause)) / SAMPLE_RATE
        if at >= seconds:
            break
    audio = np.concatenate(pieces)
    weights, head = clip_motion(phones, audio, SAMPLE_RATE, style, [TAKE_SEED, seed])
    return ActorTake(audio=audio, weights=weights, head=head, sentences=len(pieces) // 2)
