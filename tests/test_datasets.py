"""Dataset loaders on small fabricated folders in the published VOCASet and HDTF layouts."""
import os
import pickle

import numpy as np
import pytest
import soundfile as sf

from difface_usd.datasets import detect_layout, open_dataset
from difface_usd.datasets.files import load_pickle
from difface_usd.datasets.vocaset import SUBJECTS
from difface_usd.errors import AudioError, DatasetError

TRAIN, TEST = SUBJECTS["train"][0], SUBJECTS["test"][1]


def make_folders(root, *names):
    for name in names:
        (root / name).mkdir(parents=True)
    return root


def write_wav(path, seconds, sr=22050, seed=0):
    rng = np.random.default_rng(seed)
    sf.write(path, (0.1 * rng.standard_normal(int(seconds * sr))).astype(np.float32), sr)


@pytest.fixture
def vocaset(tmp_path):
    root = make_folders(tmp_path / "voca", "vertices_npy", "wav")
    rng = np.random.default_rng(1)
    templates = {}
    for subject in (TRAIN, TEST):
        templates[subject] = rng.standard_normal((5023, 3)) * 0.1        # float64, as the real file
        for sentence in (1, 25):
            stem = f"{subject}_sentence{sentence:02d}"
            frames = np.arange(12 * 5023 * 3, dtype=np.float32).reshape(12, 15069)   # 12 frames at 60 fps
            np.save(root / "vertices_npy" / f"{stem}.npy", frames)
            write_wav(root / "wav" / f"{stem}.wav", 0.2)
    np.save(root / "vertices_npy" / f"{TRAIN}_sentence03.npy", np.zeros((4, 15069), np.float32))  # no wav
    with open(root / "templates.pkl", "wb") as fh:
        pickle.dump(templates, fh, protocol=2)
    return root, templates


def test_vocaset_layout_splits_and_clip(vocaset):
    root, templates = vocaset
    assert detect_layout(root) == "vocaset"
    every = open_dataset(root)
    assert len(every) == 4 and every.subjects == sorted([TRAIN, TEST])   # the take without a wav is skipped
    train = open_dataset(root, split="train")
    assert [c for c in train._items] == [(f"{TRAIN}_sentence01", TRAIN, 1), (f"{TRAIN}_sentence25", TRAIN, 25)]
    test = open_dataset(root, split="test")
    assert len(test) == 1 and test[0].id == f"{TEST}_sentence25"         # test uses sentences 21-40 only
    clip = train[0]
    assert clip.fps == 30 and clip.subject == TRAIN and clip.meta["sentence"] == 1
    assert clip.vertices.shape == (6, 5023, 3) and clip.vertices.dtype == np.float32
    expected = np.arange(12 * 15069, dtype=np.float32).reshape(12, 5023, 3)[::2]
    np.testing.assert_array_equal(clip.vertices, expected)               # 60 -> 30 fps keeps even frames
    np.testing.assert_allclose(clip.template, templates[TRAIN].astype(np.float32))
    assert clip.sample_rate == 22050 and clip.audio.ndim == 1 and clip.n_frames == 6


def test_vocaset_errors_name_the_file(vocaset):
    root, _ = vocaset
    with pytest.raises(DatasetError, match="unknown split 'dev'"):
        open_dataset(root, split="dev")
    np.save(root / "vertices_npy" / f"{TRAIN}_sentence01.npy", np.zeros((4, 300), np.float32))
    with pytest.raises(DatasetError, match=r"sentence01\.npy: 100 vertices, expected 5023"):
        open_dataset(root, split="train")[0]
    write_wav(root / "wav" / f"{TRAIN}_sentence25.wav", 0.2)
    sf.write(root / "wav" / f"{TRAIN}_sentence25.wav", np.zeros(4000, np.float32), 22050)
    with pytest.raises(AudioError, match=r"sentence25\.wav.*silent"):
        open_dataset(root, split="train")[1]


class _Evil:
    def __reduce__(self):
        return (os.system, ("touch PWNED",))


def test_restricted_unpickler_refuses_code(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    evil = tmp_path / "templates.pkl"
    evil.write_bytes(pickle.dumps({"a": _Evil()}))
    with pytest.raises(DatasetError, match=r"templates\.pkl: pickle refers to posix\.system"):
        load_pickle(evil)
    assert not (tmp_path / "PWNED").exists()
    odd = tmp_path / "odd.pkl"
    odd.write_bytes(pickle.dumps({"when": __import__("datetime").date(2020, 1, 1)}))
    with pytest.raises(DatasetError, match="datetime.date"):
        load_pickle(odd)
    broken = tmp_path / "broken.pkl"
    broken.write_bytes(b"\x80\x04not a pickle")
    with pytest.raises(DatasetError, match=r"broken\.pkl: cannot read pickle"):
        load_pickle(broken)
    ok = tmp_path / "ok.pkl"
    payload = {"x": np.arange(6, dtype=np.float32).reshape(2, 3), "n": np.float64(2.5), "names": ["a", (1, 2)],
               "tags": {"a", "b"}, "raw": b"\x00\x01"}
    for protocol in range(pickle.HIGHEST_PROTOCOL + 1):
        ok.write_bytes(pickle.dumps(payload, protocol=protocol))
        back = load_pickle(ok)
        np.testing.assert_array_equal(back["x"], payload["x"])
        assert back["n"] == 2.5 and back["names"] == ["a", (1, 2)] and back["tags"] == {"a", "b"}
        assert back["raw"] == b"\x00\x01"


@pytest.fixture
def hdtf(tmp_path):
    root = make_folders(tmp_path / "hdtf", "metrical_tracker_dict", "wav")
    rng = np.random.default_rng(2)
    for k in range(45):
        name = f"WDA_Speaker{k:02d}_000"
        track = {"global_pose": rng.normal(0, 0.1, (9, 3))}
        if k == 0:
            track["vertice"] = rng.normal(0, 0.1, (9, 15069)).astype(np.float32)
        with open(root / "metrical_tracker_dict" / f"{name}.pkl", "wb") as fh:
            pickle.dump(track, fh)
        if k in (0, 33, 44):
            write_wav(root / "wav" / f"{name}.wav", 0.3, sr=16000, seed=k)
    return root


def test_hdtf_layout_and_official_splits(hdtf):
    assert detect_layout(hdtf) == "hdtf"
    assert len(open_dataset(hdtf)) == 45
    test, val, train = (open_dataset(hdtf, split=s) for s in ("test", "val", "train"))
    assert (len(test), len(val), len(train)) == (32, 8, 5)
    assert val.subjects[0] == "WDA_Speaker32_000" and train.subjects[0] == "WDA_Speaker40_000"
    clip = test[0]
    assert clip.head.shape == (9, 3) and clip.head.dtype == np.float32 and clip.fps == 30
    assert clip.vertices.shape == (9, 5023, 3) and clip.template is None and clip.sample_rate == 16000
    assert val[1].vertices is None and val[1].head.shape == (9, 3)
    with pytest.raises(AudioError, match=r"WDA_Speaker01_000\.wav.*not found"):
        test[1]


def test_hdtf_bad_track(hdtf):
    with open(hdtf / "metrical_tracker_dict" / "WDA_Speaker00_000.pkl", "wb") as fh:
        pickle.dump({"global_pose": np.zeros((9, 6))}, fh)
    with pytest.raises(DatasetError, match=r"WDA_Speaker00_000\.pkl: 'global_pose' must be"):
        open_dataset(hdtf)[0]


def test_detect_layout_errors(tmp_path):
    with pytest.raises(DatasetError, match="missing.*not found"):
        detect_layout(tmp_path / "missing")
    with pytest.raises(DatasetError, match="unrecognised dataset layout"):
        detect_layout(tmp_path)
    (tmp_path / "manifest.json").write_text("{}")
    assert detect_layout(tmp_path) == "corpus"
