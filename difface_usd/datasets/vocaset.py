"""VOCASet in the layout FaceFormer published: ``vertices_npy/<Subject>_sentenceNN.npy`` ([F, 15069]
at 60 fps), ``wav/<Subject>_sentenceNN.wav`` and ``templates.pkl`` (subject -> [5023, 3], metres).

Splits are FaceFormer's (the VOCA paper's subjects): 8 training subjects on sentences 1-40,
2 validation and 2 test subjects on sentences 21-40.
"""
from __future__ import annotations

from pathlib import Path

from difface_usd.audio_io import load_audio
from difface_usd.datasets.base import Clip
from difface_usd.datasets.files import as_points, load_npy, load_pickle
from difface_usd.errors import DatasetError

N_VERTICES = 5023
SOURCE_FPS = 60

SUBJECTS = {
    "train": ("FaceTalk_170728_03272_TA", "FaceTalk_170904_00128_TA", "FaceTalk_170725_00137_TA",
              "FaceTalk_170915_00223_TA", "FaceTalk_170811_03274_TA", "FaceTalk_170913_03279_TA",
              "FaceTalk_170904_03276_TA", "FaceTalk_170912_03278_TA"),
    "val": ("FaceTalk_170811_03275_TA", "FaceTalk_170908_03277_TA"),
    "test": ("FaceTalk_170809_00138_TA", "FaceTalk_170731_00024_TA"),
}
SENTENCES = {"train": range(1, 41), "val": range(21, 41), "test": range(21, 41)}
SPLITS = ("train", "val", "test", "all")


def is_vocaset(root: Path) -> bool:
    return (root / "vertices_npy").is_dir() and (root / "wav").is_dir() and (root / "templates.pkl").is_file()


def _parse(stem: str) -> tuple[str, int] | None:
    subject, _, sentence = stem.rpartition("_")
    digits = sentence[-2:]
    return (subject, int(digits)) if subject and digits.isdigit() else None


class VocaSet:
    """Lazy VOCASet loader; ``dataset[i]`` reads one take, subsampled from 60 to ``fps``."""

    def __init__(self, root: str | Path, split: str = "all", fps: int = 30):
        self.root = Path(root)
        if split not in SPLITS:
            raise DatasetError(f"{self.root}: unknown split {split!r} (use one of {', '.join(SPLITS)})")
        if not is_vocaset(self.root):
            raise DatasetError(f"{self.root}: not a VOCASet folder (need vertices_npy/, wav/, templates.pkl)")
        if SOURCE_FPS % fps:
            raise DatasetError(f"{self.root}: fps {fps} does not divide VOCASet's {SOURCE_FPS} fps")
        self.fps, self.split, self._step = fps, split, SOURCE_FPS // fps
        templates = load_pickle(self.root / "templates.pkl")
        if not isinstance(templates, dict):
            raise DatasetError(f"{self.root / 'templates.pkl'}: expected a dict subject -> template")
        self._templates = templates
        self._items: list[tuple[str, str, int]] = []
        for npy in sorted((self.root / "vertices_npy").glob("*.npy")):
            parsed = _parse(npy.stem)
            if parsed is None or not (self.root / "wav" / f"{npy.stem}.wav").is_file():
                continue    # FaceFormer likewise skips takes without both files
            subject, sentence = parsed
            if split == "all" or (subject in SUBJECTS[split] and sentence in SENTENCES[split]):
                self._items.append((npy.stem, subject, sentence))
        self.subjects = sorted({s for _, s, _ in self._items})

    def __len__(self) -> int:
        return len(self._items)

    def __getitem__(self, index: int) -> Clip:
        stem, subject, sentence = self._items[index]
        if subject not in self._templates:
            raise DatasetError(f"{self.root / 'templates.pkl'}: no template for subject {subject!r}")
        template = as_points(self._templates[subject], f"{self.root / 'templates.pkl'}[{subject}]", N_VERTICES)
        npy = self.root / "vertices_npy" / f"{stem}.npy"
        vertices = as_points(load_npy(npy), str(npy), N_VERTICES)[:: self._step]
        wav = self.root / "wav" / f"{stem}.wav"
        audio, sr = load_audio(wav)
        return Clip(id=stem, subject=subject, fps=float(self.fps), audio=audio, sample_rate=sr,
                    vertices=vertices, template=template,
                    meta={"dataset": "vocaset", "sentence": sentence, "wav": str(wav), "vertices": str(npy)})
