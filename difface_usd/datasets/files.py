"""Reading dataset files safely: pickles through an allow-list, vertex arrays.

Published datasets ship Python pickles (VOCASet ``templates.pkl``, HDTF tracker dicts). A plain
``pickle.load`` of a downloaded file runs whatever code it names, so these are read with an
unpickler that admits only numpy arrays, dtypes, scalars and the builtin containers.
"""
from __future__ import annotations

import codecs
import pickle
from collections import OrderedDict
from pathlib import Path

import numpy as np

from difface_usd.errors import DatasetError

_np_core = np._core   # numpy >= 2; old pickles name ``numpy.core``, which numpy 2 only aliases

_ALLOWED = {
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
    ("collections", "OrderedDict"): OrderedDict,
    ("_codecs", "encode"): codecs.encode,   # protocol-2 pickles from Python 3 store bytes this way
}
for _builtin in (set, frozenset, bytearray, complex):      # containers/values without their own opcode
    _ALLOWED[("builtins", _builtin.__name__)] = _builtin
for _mod in ("numpy.core", "numpy._core"):
    _ALLOWED[(f"{_mod}.multiarray", "_reconstruct")] = _np_core.multiarray._reconstruct
    _ALLOWED[(f"{_mod}.multiarray", "scalar")] = _np_core.multiarray.scalar
    _ALLOWED[(f"{_mod}.numeric", "_frombuffer")] = _np_core.numeric._frombuffer
# numpy scalar types appear as dtype constructors' arguments in some pickles
for _name in ("float16", "float32", "float64", "int8", "int16", "int32", "int64", "uint8", "uint16",
              "uint32", "uint64", "bool_"):
    _ALLOWED[("numpy", _name)] = getattr(np, _name)


class _RestrictedUnpickler(pickle.Unpickler):
    def __init__(self, file, source: Path):
        super().__init__(file, encoding="latin1")   # VOCASet's pickles were written by Python 2
        self.source = source

    def find_class(self, module: str, name: str):
        if module == "__builtin__":                         # Python 2 name, also used by protocols 0-2
            module = "builtins"
        try:
            return _ALLOWED[(module, name)]
        except KeyError:
            raise DatasetError(f"{self.source}: pickle refers to {module}.{name}; only numpy arrays and "
                               "basic types are allowed in dataset pickles") from None


def load_pickle(path: str | Path):
    """Unpickle ``path`` admitting only numpy arrays/dtypes/scalars and builtin types."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"{path}: file not found")
    try:
        with open(path, "rb") as fh:
            return _RestrictedUnpickler(fh, path).load()
    except DatasetError:
        raise
    except Exception as exc:  # noqa: BLE001 - any failure of a malformed pickle is the file's fault
        raise DatasetError(f"{path}: cannot read pickle ({type(exc).__name__}: {exc})") from exc


def as_points(array, source: str, n_vertices: int | None = None) -> np.ndarray:
    """``[F, V*3]`` or ``[F, V, 3]`` (or ``[V*3]`` / ``[V, 3]`` for a template) as float32 ``[..., V, 3]``."""
    a = np.asarray(array)
    if a.dtype == object or not np.issubdtype(a.dtype, np.number):
        raise DatasetError(f"{source}: expected a numeric vertex array, got dtype {a.dtype}")
    if a.shape[-1] != 3:
        if a.shape[-1] % 3:
            raise DatasetError(f"{source}: last axis {a.shape[-1]} is not a multiple of 3")
        a = a.reshape(*a.shape[:-1], a.shape[-1] // 3, 3)
    if n_vertices is not None and a.shape[-2] != n_vertices:
        raise DatasetError(f"{source}: {a.shape[-2]} vertices, expected {n_vertices}")
    return a.astype(np.float32)


def load_npy(path: Path) -> np.ndarray:
    if not path.is_file():
        raise DatasetError(f"{path}: file not found")
    try:
        return np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise DatasetError(f"{path}: cannot read .npy ({exc})") from exc
