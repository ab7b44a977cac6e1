"""Who speaks: the voice roster, actor splits and the sentence pools.

Actors are split by position so every split mixes engines; the held-out voice (flite ``awb``, a
Scottish male no other actor uses) never appears outside the ``unseen_voice`` split.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from difface_usd.corpus.sentences import generate_sentences
from difface_usd.corpus.style import SpeakingStyle
from difface_usd.corpus.tts import Voice

# (engine, voice name, supports pitch). Positions 4, 5, 10, 11 (val, test, val, test) mix engines.
ROSTER = (
    ("flite", "slt", True), ("flite", "rms", True), ("festival", "voice_cmu_us_slt_arctic_hts", False),
    ("espeak", "en-us+f3", True), ("flite", "kal16", True), ("festival", "voice_kal_diphone", False),
    ("espeak", "en-us+m3", True), ("flite", "slt", True), ("festival", "voice_cmu_us_slt_arctic_hts", False),
    ("flite", "rms", True), ("espeak", "en-029+f2", True), ("espeak", "en-gb-scotland+m2", True),
)
UNSEEN_VOICE = ("flite", "awb", True)
SPLITS = ("train", "val", "test", "unseen_voice")


@dataclass(frozen=True)
class Actor:
    id: str
    voice: Voice
    style: SpeakingStyle
    split: str


def actor_split(index: int, n_actors: int) -> str:
    if n_actors < 6:                       # tiny corpora: the last actor is the test speaker
        return "test" if index == n_actors - 1 and n_actors > 1 else "train"
    return {4: "val", 5: "test"}.get(index % 6, "train")


def _voice(entry, rng: np.random.Generator) -> Voice:
    engine, name, pitched = entry
    rate = round(float(rng.uniform(0.88, 1.12)), 2)
    pitch = round(float(rng.uniform(-2.0, 2.0)), 1) if pitched else 0.0
    return Voice(engine, name, rate, pitch)


def make_actors(seed: int, n_actors: int, n_unseen: int) -> list[Actor]:
    actors = []
    for i in range(n_actors + n_unseen):
        rng = np.random.default_rng([seed, 0xAC7, i])
        unseen = i >= n_actors
        entry = UNSEEN_VOICE if unseen else ROSTER[i % len(ROSTER)]
        split = "unseen_voice" if unseen else actor_split(i, n_actors)
        actors.append(Actor(f"actor{i:02d}", _voice(entry, rng), SpeakingStyle.sample(rng), split))
    return actors


def sentence_pools(seed: int, per_actor: int) -> dict[str, list[tuple[str, str]]]:
    """Disjoint (id, text) pools: train has twice the sentences of val and test, so train actors
    read overlapping but different subsets (one sentence, several speakers and styles)."""
    texts = generate_sentences(4 * per_actor, seed)
    order = np.random.default_rng([seed, 0x5E7]).permutation(len(texts))
    ids = [(f"s{int(k):04d}", texts[int(k)]) for k in order]
    return {"train": ids[: 2 * per_actor], "val": ids[2 * per_actor: 3 * per_actor],
            "test": ids[3 * per_actor:], "unseen_voice": ids[3 * per_actor:]}


def readings(actor: Actor, pools: dict, per_actor: int, seed: int, index: int) -> list[tuple[str, str]]:
    pool = pools[actor.split]
    if len(pool) <= per_actor:
        return list(pool)
    pick = np.random.default_rng([seed, 0x4EAD, index]).choice(len(pool), per_actor, replace=False)
    return [pool[int(k)] for k in sorted(pick)]
