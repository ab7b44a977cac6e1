"""One small interface for every motion dataset (VOCASet, HDTF, our synthetic corpus).

``open_dataset(path, split)`` recognises the layout from the files present and returns a lazy
``MotionDataset``: a ``manifest.json`` is our corpus format, ``vertices_npy/`` + ``wav/`` +
``templates.pkl`` is VOCASet (FaceFormer layout), ``metrical_tracker_dict/`` + ``wav/`` is HDTF.
"""
from __future__ import annotations

from pathlib import Path

from difface_usd.datasets.base import Clip, MotionDataset
from difface_usd.errors import DatasetError

__all__ = ["Clip", "MotionDataset", "detect_layout", "open_dataset"]


def detect_layout(path: str | Path) -> str:
    """``"corpus"``, ``"vocaset"`` or ``"hdtf"`` for the dataset folder ``path``."""
    from difface_usd.datasets.hdtf import is_hdtf
    from difface_usd.datasets.vocaset import is_vocaset

    root = Path(path)
    if not root.is_dir():
        raise DatasetError(f"{root}: dataset folder not found")
    if (root / "manifest.json").is_file():
        return "corpus"
    if is_vocaset(root):
        return "vocaset"
    if is_hdtf(root):
        return "hdtf"
    raise DatasetError(f"{root}: unrecognised dataset layout (expected manifest.json, a VOCASet folder "
                       "with vertices_npy/, wav/, templates.pkl, or an HDTF folder with "
                       "metrical_tracker_dict/ and wav/)")


def open_dataset(path: str | Path, split: str = "all", **options) -> MotionDataset:
    """Open the dataset at ``path`` (layout detected) restricted to ``split``."""
    layout = detect_layout(path)
    if layout == "corpus":
        # contract with the corpus loader: ``difface_usd.datasets.corpus.open_corpus(path, split, **options)``
        try:
            from difface_usd.datasets import corpus
        except ModuleNotFoundError as exc:
            if exc.name != "difface_usd.datasets.corpus":
                raise
            raise DatasetError(f"{path}: corpus datasets need difface_usd.datasets.corpus, "
                               "which this build lacks") from None
        return corpus.open_corpus(path, split=split, **options)
    if layout == "vocaset":
        from difface_usd.datasets.vocaset import VocaSet

        return VocaSet(path, split=split, **options)
    from difface_usd.datasets.hdtf import HdtfPose

    return HdtfPose(path, split=split, **options)
