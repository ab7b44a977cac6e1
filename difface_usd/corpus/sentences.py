"""Our own sentence generator: a small grammar over hand-written word lists.

The lists lean on the visemes a talking head must get right (bilabials, labiodentals, rounded and
open vowels, dentals) and every word is in the CMU dictionary, so pocketsphinx can align it.
Lengths run from a one-word reply (~1 s) to four joined clauses (~12 s).
"""
from __future__ import annotations

import numpy as np

NAMES = ["Maria", "Bob", "Fiona", "Walter", "Peter", "Olivia", "Thomas", "Beth", "Victor", "Molly",
         "Owen", "Ruth", "Paul", "Vera", "Martin", "Judy"]
ADJECTIVES = ["big", "old", "warm", "pale", "brave", "fresh", "quiet", "heavy", "bright", "smooth",
              "blue", "cheap", "thin", "proud", "funny", "wooden", "broken", "famous", "purple", "shiny"]
NOUNS = ["boat", "map", "window", "garden", "piano", "river", "mirror", "basket", "feather", "moon",
         "bottle", "pillow", "village", "rope", "thumb", "valley", "office", "bridge", "oven", "zoo",
         "movie", "photo", "bubble", "wolf", "shoe", "fox", "violin", "museum", "balloon", "wheel"]
PLURALS = ["boats", "maps", "windows", "apples", "pebbles", "ropes", "bottles", "feathers", "flowers",
           "marbles", "potatoes", "puppies", "mouths", "voices", "moths", "wolves", "bubbles", "shoes"]
VERBS_PAST = ["bought", "moved", "found", "painted", "fixed", "dropped", "borrowed", "washed", "opened",
              "pushed", "followed", "measured", "admired", "packed", "threw", "showed", "polished", "buried"]
VERBS_BASE = ["buy", "move", "find", "paint", "fix", "drop", "borrow", "wash", "open", "push", "follow",
              "measure", "pack", "throw", "show", "polish", "bury", "keep"]
PLACES = ["by the river", "in the morning", "at the museum", "near the bridge", "over the valley",
          "under the moon", "before the movie", "with my mother", "from the village", "behind the office",
          "through the window", "on Thursday", "every evening", "after the photo", "in the garden"]
ADVERBS = ["slowly", "happily", "very carefully", "without a word", "for fifteen minutes", "twice",
           "almost by mistake", "with both thumbs", "as fast as possible", "quite proudly"]
REPLIES = ["Maybe.", "Beautiful!", "Of course.", "Wow!", "Perfect.", "Move over.", "Oh boy!", "Absolutely.",
           "Thank you.", "Bye for now.", "Who knows?", "Fair enough."]
WH = ["Why", "When", "Where", "How"]
JOINERS = [", and", ", but", " because", ", so", " while", ", then"]


def _pick(rng: np.random.Generator, words: list[str]) -> str:
    return words[int(rng.integers(len(words)))]


def _noun_phrase(rng: np.random.Generator) -> str:
    roll = rng.random()
    if roll < 0.3:
        return _pick(rng, NAMES)
    if roll < 0.55:
        return f"the {_pick(rng, ADJECTIVES)} {_pick(rng, NOUNS)}"
    if roll < 0.75:
        return f"{int(rng.integers(2, 10))} {_pick(rng, PLURALS)}"
    return f"a {_pick(rng, NOUNS)}" if rng.random() < 0.5 else f"my {_pick(rng, NOUNS)}"


def _clause(rng: np.random.Generator) -> str:
    subject = _pick(rng, NAMES) if rng.random() < 0.6 else f"the {_pick(rng, ADJECTIVES)} {_pick(rng, NOUNS)}"
    words = [subject, _pick(rng, VERBS_PAST), _noun_phrase(rng)]
    if rng.random() < 0.5:
        words.append(_pick(rng, PLACES))
    if rng.random() < 0.3:
        words.append(_pick(rng, ADVERBS))
    return " ".join(words)


def _question(rng: np.random.Generator) -> str:
    return f"{_pick(rng, WH)} did {_pick(rng, NAMES)} {_pick(rng, VERBS_BASE)} {_noun_phrase(rng)} {_pick(rng, PLACES)}?"


_NUMBERS = ["two", "three", "four", "five", "six", "seven", "eight", "nine"]


def _spell_numbers(text: str) -> str:
    # spelt out so that every TTS engine and the aligner read the same words
    return " ".join(_NUMBERS[int(w) - 2] if w.isdigit() and 2 <= int(w) <= 9 else w for w in text.split(" "))


def sentence(rng: np.random.Generator, clauses: int) -> str:
    """One sentence with ``clauses`` clauses (0 = a one- or two-word reply)."""
    if clauses <= 0:
        return _pick(rng, REPLIES)
    if clauses == 1 and rng.random() < 0.3:
        return _spell_numbers(_question(rng))
    parts = [_clause(rng)]
    for _ in range(clauses - 1):
        parts.append(f"{_pick(rng, JOINERS)} {_clause(rng)}")
    text = "".join(parts)
    text = text[0].upper() + text[1:]
    return _spell_numbers(text + ("!" if rng.random() < 0.15 else "."))


def generate_sentences(count: int, seed: int) -> list[str]:
    """``count`` distinct sentences, lengths spread from a reply to four clauses."""
    rng = np.random.default_rng([seed, 0x5E47])
    out: list[str] = []
    seen: set[str] = set()
    while len(out) < count:
        clauses = int(rng.choice([0, 1, 1, 2, 2, 2, 3, 3, 4]))
        text = sentence(rng, clauses)
        if text not in seen:
            seen.add(text)
            out.append(text)
    return out


def vocabulary() -> set[str]:
    """Every word the generator can emit (lower case, punctuation stripped)."""
    lists = [NAMES, ADJECTIVES, NOUNS, PLURALS, VERBS_PAST, VERBS_BASE, PLACES, ADVERBS, REPLIES, WH,
             JOINERS, _NUMBERS, ["the", "a", "my", "did"]]
    words = set()
    for entries in lists:
        for entry in entries:
            words.update(w.strip(",.!?").lower() for w in entry.split())
    return words - {""}
