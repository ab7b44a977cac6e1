"""Write .npz files whose bytes depend only on the arrays (numpy's savez stamps the current time)."""
from __future__ import annotations

import io
import os
import zipfile
from pathlib import Path

import numpy as np

from difface_usd.atomic import write_bytes

_EPOCH = (1980, 1, 1, 0, 0, 0)   # earliest date a zip entry can carry


def npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    """Deflated npz with fixed entry dates and permissions, entries in the given order."""
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as archive:
        for name, array in arrays.items():
            array = np.asarray(array)
            if array.dtype.hasobject:
                raise TypeError(f"{name}: object arrays would need pickle")
            payload = io.BytesIO()
            np.lib.format.write_array(payload, array, allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_EPOCH)
            info.compress_type = zipfile.ZIP_DEFLATED
            info.external_attr = 0o644 << 16
            archive.writestr(info, payload.getvalue(), compresslevel=9)
    return out.getvalue()


def save_npz(path: str | os.PathLike, arrays: dict[str, np.ndarray]) -> Path:
    return write_bytes(path, npz_bytes(arrays), make_parents=True)
