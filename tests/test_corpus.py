"""Corpus generation (real TTS, real files), its format, and the CorpusDataset loader."""
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
from click.testing import CliRunner

from difface_usd.assets import ARKIT_NAMES, default_head
from difface_usd.corpus import augment
from difface_usd.corpus.sentences import generate_sentences, vocabulary
from difface_usd.datasets import open_dataset
from difface_usd.datasets.corpus import CorpusDataset
from difface_usd.errors import DatasetError, DiffaceError

SAMPLE = Path(__file__).parent / "data" / "corpus_sample"
needs_tts = pytest.mark.skipif(not (shutil.which("flite") and shutil.which("sox")), reason="flite/sox not installed")


def _tree(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def tiny_corpus(tmp_path_factory):
    """2 actors x 2 sentences plus the held-out voice, built through the CLI with 2 workers."""
    from difface_cli.main import cli

    out = tmp_path_factory.mktemp("corpus") / "c"
    result = CliRunner().invoke(cli, ["corpus", "build", "--out", str(out), "--seed", "3", "--actors", "2",
                                      "--sentences", "2", "--workers", "2", "--json"])
    assert result.exit_code == 0, result.output
    return out, json.loads(result.output)


@needs_tts
def test_build_is_deterministic_for_a_seed(tiny_corpus, tmp_path):
    from difface_usd.corpus.build import build_corpus

    first, _ = tiny_corpus
    build_corpus(tmp_path / "again", seed=3, actors=2, sentences=2, workers=1)
    assert _tree(first) == _tree(tmp_path / "again")
    other = build_corpus(tmp_path / "other", seed=4, actors=2, sentences=2, workers=1)
    assert other["clips"][0]["text"] != json.loads((first / "manifest.json").read_text())["clips"][0]["text"] \
        or _tree(first) != _tree(tmp_path / "other")


@needs_tts
def test_manifest_splits_by_actor_sentence_and_voice(tiny_corpus):
    root, summary = tiny_corpus
    manifest = json.loads((root / "manifest.json").read_text())
    assert manifest["format"] == "difface-corpus" and manifest["format_version"] == 1 and manifest["seed"] == 3
    clips = manifest["clips"]
    assert summary["clips"] == len(clips) == 6
    by_split = {s: [c for c in clips if c["split"] == s] for s in ("train", "test", "unseen_voice")}
    actors = {s: {c["actor"] for c in cs} for s, cs in by_split.items()}
    sentences = {s: {c["sentence"] for c in cs} for s, cs in by_split.items()}
    assert actors["train"].isdisjoint(actors["test"]) and actors["train"].isdisjoint(actors["unseen_voice"])
    assert sentences["train"].isdisjoint(sentences["test"])
    held_out = {c["voice"].split("-")[1] for c in by_split["unseen_voice"]}
    assert held_out == {"awb"} and all("awb" not in c["voice"] for c in by_split["train"] + by_split["test"])
    for clip in clips:
        info = sf.info(root / clip["audio"])
        assert info.samplerate == 16000 and info.channels == 1
        assert abs(info.duration - clip["duration"]) < 1e-3
        assert clip["frames"] == round(clip["duration"] * clip["fps"])
        assert 0.5 < clip["duration"] < 14.0
    assert all(c["alignment_check"]["median_ms"] < 40 for c in clips if c["alignment_check"])


@needs_tts
def test_committed_sample_is_what_the_code_builds(tmp_path):
    """tests/data/corpus_sample = difface corpus build --seed 0 --actors 2 --sentences 1 --unseen-actors 0."""
    from difface_usd.corpus.build import build_corpus

    build_corpus(tmp_path / "s", seed=0, actors=2, sentences=1, unseen_actors=0, workers=1)
    assert _tree(tmp_path / "s") == _tree(SAMPLE)


def test_loader_reads_the_committed_sample_consistently():
    head = default_head()
    data = open_dataset(SAMPLE, split="all")
    assert isinstance(data, CorpusDataset) and len(data) == 2 and data.subjects == ["actor00", "actor01"]
    for i in range(len(data)):
        clip = data[i]
        f = clip.n_frames
        assert clip.vertices.shape == (f, len(head.points), 3) and clip.vertices.dtype == np.float32
        assert clip.head.shape == (f, 3) and clip.template.shape == head.points.shape
        assert clip.sample_rate == 16000 and abs(len(clip.audio) / 16000 * clip.fps - f) <= 0.5
        weights = clip.meta["weights"]
        assert weights.shape == (f, len(ARKIT_NAMES))
        np.testing.assert_allclose(clip.vertices, head.pose(weights), atol=1e-6)
        phones = clip.meta["phonemes"]
        assert phones[0][1] == 0.0 and abs(phones[-1][2] - len(clip.audio) / 16000) < 0.02
        assert all(a[2] == pytest.approx(b[1]) for a, b in zip(phones, phones[1:]))   # contiguous
    assert [c.id for c in CorpusDataset(SAMPLE, split="test")] == ["actor01_s0001"]
    assert len(CorpusDataset(SAMPLE, split="val")) == 0


def test_loader_errors_name_the_file(tmp_path):
    with pytest.raises(DatasetError, match="unknown split"):
        CorpusDataset(SAMPLE, split="nope")
    with pytest.raises(DiffaceError, match="manifest.json"):
        CorpusDataset(tmp_path, split="all")
    broken = tmp_path / "broken"
    shutil.copytree(SAMPLE, broken)
    (broken / "motion" / "actor00_s0002.npz").write_bytes(b"garbage")
    with pytest.raises(DatasetError, match="actor00_s0002.npz"):
        CorpusDataset(broken)[0]


@needs_tts
def test_tempo_change_keeps_phone_times_on_the_audio():
    sr = 16000
    t = np.arange(2 * sr) / sr
    audio = (0.3 * np.sin(2 * np.pi * 200 * t) * (t > 1.0)).astype(np.float32)   # a tone from 1.0 s
    phones = [("sil", 0.0, 1.0), ("aa", 1.0, 2.0)]
    out, moved = augment.apply_timing(audio, sr, phones, {"kind": "tempo", "factor": 1.08})
    assert abs(moved[-1][2] - len(out) / sr) < 1e-6
    onset = np.argmax(np.abs(out) > 0.05) / sr
    assert abs(onset - moved[1][1]) < 0.03


def test_noise_is_added_at_the_requested_snr():
    rng = np.random.default_rng(0)
    # half pause, half voice: SNR is relative to the speech, not to the pauses
    t = np.arange(32000) / 16000
    speech = (0.2 * np.abs(np.sin(2 * np.pi * 180 * t)) * (t >= 1.0)).astype(np.float32)
    for snr in (36.0, 24.0):
        noisy = augment.add_noise(speech, snr, rng)
        voiced = speech[t >= 1.0].astype(np.float64)
        measured = 10 * np.log10(np.mean(voiced ** 2) / np.mean((noisy - speech) ** 2.0))
        assert abs(measured - snr) < 0.5


def test_sentence_generator_is_ours_deterministic_and_alignable():
    a, b = generate_sentences(60, seed=1), generate_sentences(60, seed=1)
    assert a == b and len(set(a)) == 60 and a != generate_sentences(60, seed=2)
    words = [len(s.split()) for s in a]
    assert min(words) <= 2 and max(words) >= 20          # ~1 s replies up to ~12 s sentences
    pocketsphinx = pytest.importorskip("pocketsphinx")
    model = Path(pocketsphinx.get_model_path())
    dictionary = next(model.rglob("cmudict-en-us.dict"))
    known = {line.split()[0] for line in dictionary.read_text().splitlines() if line.strip()}
    assert vocabulary() <= known


DEMO = Path(__file__).parent.parent / "difface_usd" / "data" / "demo"


def test_bundled_demo_line_is_short_16k_mono_with_its_phones():
    info = sf.info(DEMO / "line.wav")
    assert info.samplerate == 16000 and info.channels == 1 and info.duration <= 10.0
    meta = json.loads((DEMO / "line.json").read_text())
    assert meta["text"] == (DEMO / "line.txt").read_text().strip()
    assert meta["phonemes"][0][1] == 0.0 and abs(meta["phonemes"][-1][2] - info.duration) < 0.02
    assert sum(p[0] in ("p", "b", "m") for p in meta["phonemes"]) >= 5


@pytest.mark.skipif(not shutil.which("festival"), reason="festival not installed")
def test_demo_line_regenerates_bit_for_bit(tmp_path):
    from difface_usd.corpus.demo_clip import make_demo_clip

    make_demo_clip(tmp_path)
    for name in ("line.wav", "line.json", "line.txt"):
        assert (tmp_path / name).read_bytes() == (DEMO / name).read_bytes()


def test_stats_of_the_sample_report_closures_and_durations():
    from difface_usd.corpus.stats import corpus_stats

    stats = corpus_stats(SAMPLE)
    assert stats["summary"]["clips"] == 2 and stats["bytes_on_disk"] > 100_000
    assert stats["closure"]["train"]["mean_pbm_closure_rate"] == 1.0
    assert stats["closure"]["test"]["median_max_aperture_mm"] > 5.0


def test_asset_corpus_and_loader_import_neither_torch_nor_pxr():
    import subprocess
    import sys

    code = ("import sys, difface_usd.assets.build, difface_usd.corpus.build, difface_usd.corpus.stats, "
            "difface_usd.datasets.corpus; print(' '.join(sys.modules))")
    loaded = set(subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True).stdout.split())
    assert not {m for m in loaded if m in ("torch", "pxr", "pocketsphinx") or m.startswith(("torch.", "pxr."))}


def test_unwritable_output_fails_fast_with_a_named_path(tmp_path):
    import subprocess
    import sys

    blocker = tmp_path / "file"
    blocker.write_text("x")
    done = subprocess.run([sys.executable, "-m", "difface_cli.main", "corpus", "build", "--out", str(blocker / "c"),
                           "--actors", "1", "--sentences", "1", "--unseen-actors", "0", "--json"],
                          capture_output=True, text=True)
    assert done.returncode == 2 and f"difface: error: {blocker / 'c'}" in done.stderr
    assert blocker.read_text() == "x"


def test_style_ambiguity_floor_grows_with_the_spread_of_styles(tmp_path):
    """The Lip-Sync floor re-animates the test clip with the train actors' styles: the same style
    gives (almost) the clip itself, a far-off amplitude a clearly larger DTW."""
    from difface_usd.corpus.stats import style_ambiguity

    def floor_with(train_style):
        root = tmp_path / str(len(list(tmp_path.iterdir())))
        shutil.copytree(SAMPLE, root)
        manifest = json.loads((root / "manifest.json").read_text())
        manifest["actors"]["actor00"]["style"] = train_style
        (root / "manifest.json").write_text(json.dumps(manifest))
        return style_ambiguity(root, "test")["lip_sync_floor_mm"]

    actors = json.loads((SAMPLE / "manifest.json").read_text())["actors"]
    same = floor_with(dict(actors["actor01"]["style"], target_jitter=0.0))
    wide = floor_with(dict(actors["actor01"]["style"], target_jitter=0.0, amplitude=0.6, jaw=0.6))
    assert 0.0 <= same < 0.35 and wide > 3 * same + 0.3
    with pytest.raises(ValueError, match="no unaugmented 'val' clips"):
        style_ambiguity(SAMPLE, "val")


@needs_tts
def test_a_continuous_take_moves_the_head_on_across_its_sentences():
    """One recording of several sentences, its head made over the whole of it: no cut where one
    sentence ends and the next begins (the corpus' clips each start their own wander)."""
    from difface_usd.corpus.motion import FPS
    from difface_usd.corpus.style import SpeakingStyle
    from difface_usd.corpus.takes import continuous_take
    from difface_usd.corpus.tts import Voice

    take = continuous_take(Voice("flite", "slt"), SpeakingStyle(head_amplitude=1.2), seconds=6.0, seed=1)
    assert take.seconds >= 6.0 and take.sentences >= 2
    assert len(take.audio) / 16000 == pytest.approx(take.seconds, abs=1.5 / FPS)
    assert take.weights.shape == (len(take.head), len(ARKIT_NAMES)) and np.isfinite(take.head).all()
    steps = np.degrees(np.abs(np.diff(take.head, axis=0))).max()
    assert steps < 3.0             # degrees a frame (band-limited to 4 Hz); two sentences' own wanders jump more
    assert np.degrees(take.head).std(axis=0).min() > 0.1
    again = continuous_take(Voice("flite", "slt"), SpeakingStyle(head_amplitude=1.2), seconds=6.0, seed=1)
    np.testing.assert_array_equal(again.head, take.head)
