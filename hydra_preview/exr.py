"""EXR frames through OpenEXR: RGBA half, Z and N.x/N.y/N.z float, ZIP, typed metadata.

Written to a temporary file in the destination folder and renamed, so a reader never sees a
half-written frame. Channel arrays are made C-contiguous: OpenEXR silently garbles strided views.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import OpenEXR

from difface_usd.atomic import replacing
from difface_usd.errors import OutputError

from .raster import Frame


def frame_path(out_dir: Path, name: str, frame: int, ext: str) -> Path:
    """`name.####.ext`, the stage's frame number padded to four digits (negative frames keep their sign)."""
    return Path(out_dir) / f"{name}.{frame:04d}.{ext}"


def write_exr(path: Path, frame: Frame, metadata: dict) -> None:
    """Write one frame. `metadata` values: int, float or str (EXR int / double / string)."""
    path = Path(path)
    channels = {
        "RGBA": np.ascontiguousarray(frame.rgba, dtype=np.float16),
        "Z": np.ascontiguousarray(frame.depth, dtype=np.float32),
        "N.x": np.ascontiguousarray(frame.normal[..., 0], dtype=np.float32),
        "N.y": np.ascontiguousarray(frame.normal[..., 1], dtype=np.float32),
        "N.z": np.ascontiguousarray(frame.normal[..., 2], dtype=np.float32),
    }
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    header.update(metadata)
    with replacing(path) as tmp:
        try:
            with OpenEXR.File(header, channels) as exr:
                exr.write(str(tmp))
        except OSError as exc:
            raise OutputError(f"{path}: cannot write EXR ({exc.strerror or exc})") from None


def read_exr(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    """(channels by name, header) of an EXR file; the arrays are copies that outlive the file."""
    with OpenEXR.File(str(path), separate_channels=True) as exr:
        header = dict(exr.header())
        channels = {name: ch.pixels.copy() for name, ch in exr.channels().items()}
    return channels, header

