"""Find, resolve and decode the dialogue a UsdMediaSpatialAudio prim points at.

Resolution goes through ``Ar`` only, so a studio's own resolver keeps working and audio inside
a usdz package is read from the package's bytes. Decoding is ``difface_usd.audio_io``'s job.
"""
from __future__ import annotations

import hashlib
import math
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pxr import Ar, Sdf, Usd, UsdMedia

from difface_usd import audio_io
from difface_usd.errors import AudioError, StageError


@dataclass(frozen=True)
class ShotAudio:
    """The part of a clip that plays in the shot, placed in stage time."""

    prim: str                 # the SpatialAudio prim
    file: str                 # resolved path, as Ar names it (``pkg.usdz[line.wav]`` inside a package)
    samples: np.ndarray       # float32 mono, from mediaOffset to the end of what plays
    sample_rate: int
    start: float              # stage time code at which the first of ``samples`` plays
    media_offset: float       # seconds skipped at the head of the file
    sha256: str               # of the file's bytes

    @property
    def duration(self) -> float:
        return len(self.samples) / self.sample_rate


def anchored_asset_path(attr: Usd.Attribute) -> str:
    """The authored asset path made absolute against the layer that authored it (for messages)."""
    value = attr.Get()
    authored = value.path if value is not None else ""
    for spec in attr.GetPropertyStack(Usd.TimeCode.Default()):
        if spec.HasDefaultValue():
            return Sdf.ComputeAssetPathRelativeToLayer(spec.layer, authored) or authored
    return authored


def read_asset_bytes(resolved: str, name: str) -> bytes:
    asset = Ar.GetResolver().OpenAsset(Ar.ResolvedPath(resolved))
    if asset is None:
        raise AudioError(f"{name}: cannot open audio asset")
    if asset.GetSize() == 0:                 # GetBuffer() is None then, not b""
        raise AudioError(f"{name}: audio file is empty (0 bytes)")
    return bytes(asset.GetBuffer())


def _decode(resolved: str, data: bytes) -> tuple[np.ndarray, int]:
    if os.path.isfile(resolved):
        return audio_io.load_audio(resolved)
    # Packaged (usdz) or resolver-provided asset: hand the bytes to the decoder via a private copy.
    suffix = Path(resolved.rstrip("]").split("[")[-1]).suffix or ".wav"
    with tempfile.TemporaryDirectory(prefix="difface-audio-") as tmp:
        copy = os.path.join(tmp, "clip" + suffix)
        with open(copy, "wb") as fh:
            fh.write(data)
        try:
            return audio_io.load_audio(copy)
        except AudioError as exc:
            raise AudioError(str(exc).replace(copy, resolved)) from None


def spatial_audio(stage: Usd.Stage, path: Sdf.Path, referrer: str) -> UsdMedia.SpatialAudio:
    prim = stage.GetPrimAtPath(path)
    if not prim:
        raise StageError(f"{referrer}: difface:audio targets {path}, which does not exist")
    if not prim.IsA(UsdMedia.SpatialAudio):
        raise StageError(f"{referrer}: difface:audio targets {path}, a {prim.GetTypeName() or 'typeless prim'}"
                         " rather than a SpatialAudio prim")
    return UsdMedia.SpatialAudio(prim)


def read_shot_audio(audio: UsdMedia.SpatialAudio) -> ShotAudio:
    """Resolve, decode and place the audio of ``audio`` (composed startTime, mediaOffset, endTime)."""
    prim = audio.GetPrim()
    stage = prim.GetStage()
    file_attr = audio.GetFilePathAttr()
    value = file_attr.Get()
    if value is None or not value.path:
        raise AudioError(f"{prim.GetPath()}: filePath is empty")
    name = anchored_asset_path(file_attr)
    if not value.resolvedPath:
        raise AudioError(f"{name}: audio file not found (filePath of {prim.GetPath()})")
    data = read_asset_bytes(value.resolvedPath, name)
    samples, rate = _decode(value.resolvedPath, data)

    tcps = stage.GetTimeCodesPerSecond()
    start = float(audio.GetStartTimeAttr().Get() or 0.0)   # composed: layer offsets already applied
    offset = float(audio.GetMediaOffsetAttr().Get() or 0.0)
    end_attr = audio.GetEndTimeAttr()
    end = float(end_attr.Get()) if end_attr.HasAuthoredValue() else start
    for label, number in (("startTime", start), ("mediaOffset", offset), ("endTime", end)):
        if not math.isfinite(number):
            raise AudioError(f"{prim.GetPath()}: {label} {number!r} is not a finite number")
    total = len(samples) / rate
    if not 0.0 <= offset < total:
        raise AudioError(f"{prim.GetPath()}: mediaOffset {offset:g} s lies outside {name} ({total:.3f} s long)")
    plays = total - offset
    if end > start:                                         # endTime cuts the clip short
        plays = min(plays, (end - start) / tcps)
    first = int(round(offset * rate))
    part = samples[first:first + int(round(plays * rate))]
    part = audio_io.check_audio(part, rate, f"{name} (from mediaOffset {offset:g} s)")
    return ShotAudio(prim=str(prim.GetPath()), file=value.resolvedPath, samples=part, sample_rate=rate,
                     start=start, media_offset=offset, sha256=hashlib.sha256(data).hexdigest())
