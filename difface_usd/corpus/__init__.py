"""The synthetic speech-to-motion corpus: TTS speech with phone timings, a procedural speech rig
for ground-truth motion, and ``build_corpus`` (``difface corpus build``). See docs/corpus.md.

Nothing here is imported by the plugin at run time; the TTS programs it drives are external tools.
"""
