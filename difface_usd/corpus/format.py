"""The corpus on disk: ``manifest.json``, ``audio/<id>.wav`` (16 kHz mono), ``motion/<id>.npz``.

Writers go through a temporary file and a rename; readers never need pickle.
"""
from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import soundfile as sf

from difface_usd.assets.arkit import ARKIT_NAMES
from difface_usd.assets.deterministic_npz import npz_bytes
from difface_usd.atomic import write_bytes
from difface_usd.errors import DatasetError

FORMAT = "difface-corpus"
FORMAT_VERSION = 1
SAMPLE_RATE = 16000


class CorpusError(DatasetError):
    """A corpus folder or clip is missing or malformed."""


def write_clip_audio(path: Path, audio: np.ndarray) -> None:
    buffer = io.BytesIO()
    sf.write(buffer, np.clip(audio, -1.0, 1.0), SAMPLE_RATE, subtype="PCM_16", format="WAV")
    write_bytes(path, buffer.getvalue(), make_parents=True)


def write_clip_motion(path: Path, weights: np.ndarray, head: np.ndarray, phones, fps: float) -> None:
    write_bytes(path, npz_bytes({
        "weights": weights.astype(np.float32),
        "blendshape_names": np.array(ARKIT_NAMES),
        "head": head.astype(np.float32),
        "phone_labels": np.array([p[0] for p in phones] or [""])[: len(phones)],
        "phone_start": np.array([p[1] for p in phones], dtype=np.float64),
        "phone_end": np.array([p[2] for p in phones], dtype=np.float64),
        "fps": np.array(fps, dtype=np.float64),
    }), make_parents=True)


def read_clip_motion(path: Path) -> dict:
    try:
        with np.load(path, allow_pickle=False) as archive:
            data = {name: archive[name] for name in archive.files}
    except (OSError, ValueError) as exc:
        raise CorpusError(f"{path}: cannot read motion ({exc})") from exc
    if tuple(str(n) for n in data["blendshape_names"]) != ARKIT_NAMES:
        raise CorpusError(f"{path}: blendshape names are not the ARKit order")
    data["phones"] = [(str(l), float(s), float(e)) for l, s, e in
                      zip(data["phone_labels"], data["phone_start"], data["phone_end"])]
    return data


def write_manifest(root: Path, manifest: dict) -> None:
    text = json.dumps(manifest, indent=1, sort_keys=True) + "\n"
    write_bytes(root / "manifest.json", text.encode(), make_parents=True)


def read_manifest(root: Path) -> dict:
    path = Path(root) / "manifest.json"
    try:
        manifest = json.loads(path.read_text())
    except FileNotFoundError as exc:
        raise CorpusError(f"{path}: no corpus manifest (build one with 'difface corpus build')") from exc
    except (OSError, ValueError) as exc:
        raise CorpusError(f"{path}: unreadable manifest ({exc})") from exc
    if manifest.get("format") != FORMAT or manifest.get("format_version") != FORMAT_VERSION:
        raise CorpusError(f"{path}: not a {FORMAT} v{FORMAT_VERSION} manifest")
    return manifest
