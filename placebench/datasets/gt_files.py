"""Reading ground-truth array files (``.npy``, ``.npz``) so that a damaged file is a typed error naming it.

``numpy.load`` fails in many ways on a file that is empty, truncated or not what its name says: ``EOFError``,
``pickle.UnpicklingError`` (or anything else unpickling raises), ``zipfile.BadZipFile``, ``zlib.error``,
``ValueError``. Each becomes a :class:`~placebench.errors.GroundTruthError` naming the file, the array and
what was expected. ``.npz`` members are read inside the same guard, since ``NpzFile`` decompresses lazily.

Object arrays (VPR-Bench's ``ground_truth_new.npy``) are pickles, and a pickle can name any importable
callable. :func:`read_object_npy` reads them with a restricted unpickler that admits only what a numpy
object array of numbers and lists is made of, so a crafted file is refused before anything in it is called.
"""

from __future__ import annotations

import os
import pickle
from pathlib import Path
from typing import Any, BinaryIO

import numpy as np
import numpy.lib.format as npy_format

from placebench.errors import DatasetNotFoundError, GroundTruthError, UnsafeFileError

_MULTIARRAY = np._core.multiarray if hasattr(np, "_core") else np.core.multiarray  # numpy 2 / numpy 1

#: The only globals an object-array pickle may name: how numpy spells an array, a dtype and a scalar, under
#: the module names numpy 2 (``numpy._core``) and numpy 1 (``numpy.core``) write. Python ints, floats,
#: strings, lists, tuples and dicts need no global (pickle has opcodes for them), so nothing else is needed.
_ALLOWED_GLOBALS: dict[tuple[str, str], object] = {
    **{(module, name): getattr(_MULTIARRAY, name)
       for module in ("numpy._core.multiarray", "numpy.core.multiarray") for name in ("_reconstruct", "scalar")},
    ("numpy", "ndarray"): np.ndarray,
    ("numpy", "dtype"): np.dtype,
}


class _ArrayOnlyUnpickler(pickle.Unpickler):
    """An unpickler that resolves only :data:`_ALLOWED_GLOBALS`; any other global (``os.system``,
    ``builtins.eval``, a class with a ``__reduce__``) is refused before it is imported, let alone called."""

    def __init__(self, file: BinaryIO, where: str) -> None:
        super().__init__(file, encoding="latin1")  # numpy 1 files written by Python 2 hold latin-1 strings
        self._where = where

    def find_class(self, module: str, name: str) -> Any:
        try:
            return _ALLOWED_GLOBALS[(module, name)]
        except KeyError:
            raise UnsafeFileError(
                f"{self._where} asks to load {module}.{name}, which placebench refuses: an object array may hold "
                f"only numpy arrays, dtypes and scalars and Python numbers, strings, lists, tuples and dicts "
                f"(a pickle naming anything else can run code); nothing from the file was run") from None

    def persistent_load(self, pid: Any) -> Any:
        raise UnsafeFileError(f"{self._where} holds a persistent pickle reference, which placebench refuses")


def _check_file(p: Path, what: str, kind: str) -> None:
    if not p.is_file():
        raise DatasetNotFoundError(f"{what} {str(p)!r} does not exist")
    if p.stat().st_size == 0:
        raise GroundTruthError(f"{what} {str(p)!r} is empty (0 bytes); expected a {kind}")


def read_npy(path: str | os.PathLike[str], *, what: str = "ground truth") -> Any:
    """The array stored in the ``.npy`` file ``path``, read without pickle (an object array is refused with
    a :class:`GroundTruthError` pointing at :func:`read_object_npy`).

    Raises :class:`DatasetNotFoundError` (no file) or :class:`GroundTruthError` (anything unreadable).
    """
    p = Path(path)
    _check_file(p, what, ".npy array")
    try:
        return np.load(p, allow_pickle=False)
    except Exception as exc:  # EOFError, ValueError (object array, bad header)...: "not a readable .npy"
        raise GroundTruthError(f"cannot read {what} {str(p)!r} as a .npy array ({type(exc).__name__}: {exc})") \
            from exc


def read_object_npy(path: str | os.PathLike[str], *, what: str) -> np.ndarray:
    """The array stored in the ``.npy`` file ``path``, which may be an object array (a pickle), read safely.

    A plain (numeric) array is read without pickle. An object array is unpickled by a restricted unpickler
    that admits only numpy arrays, dtypes and scalars and Python ints, floats, strings, lists, tuples and
    dicts -- what VPR-Bench's ``ground_truth_new.npy`` (rows ``[query_index, positives]``) is made of.

    Raises :class:`DatasetNotFoundError` (no file), :class:`UnsafeFileError` (the pickle names any other
    class or function: refused before it is imported or called, naming the file and the class) or
    :class:`GroundTruthError` (empty, truncated or malformed file, a pickle that is not an array).
    """
    p = Path(path)
    where = f"{what} {str(p)!r}"
    _check_file(p, what, ".npy array")
    try:
        with p.open("rb") as fp:
            version = npy_format.read_magic(fp)
            read_header = getattr(npy_format, "_read_array_header", None)
            if read_header is not None:
                shape, _, dtype = read_header(fp, version)
            elif version == (1, 0):
                shape, _, dtype = npy_format.read_array_header_1_0(fp)
            else:
                shape, _, dtype = npy_format.read_array_header_2_0(fp)
            if not dtype.hasobject:
                fp.seek(0)
                return npy_format.read_array(fp, allow_pickle=False)
            array = _ArrayOnlyUnpickler(fp, where).load()
    except UnsafeFileError:
        raise
    except Exception as exc:  # EOFError, UnpicklingError, ValueError (bad header, bad BUILD state)...
        raise GroundTruthError(f"cannot read {where} as a .npy array ({type(exc).__name__}: {exc})") from exc
    if not isinstance(array, np.ndarray):
        raise GroundTruthError(f"{where} unpickles to {type(array).__name__}, not the object array its header "
                               f"declares")
    if array.shape != tuple(shape):
        raise GroundTruthError(f"{where} holds an array of shape {array.shape}, but its header declares {shape}")
    return array


def read_npz(path: str | os.PathLike[str], required: tuple[str, ...], optional: tuple[str, ...] = (), *,
             what: str = "ground truth", error: type[Exception] = GroundTruthError) -> dict[str, np.ndarray]:
    """The ``required`` (and present ``optional``) arrays of the ``.npz`` file ``path``, read without pickle.

    Raises :class:`DatasetNotFoundError` (no file) or ``error`` (default :class:`GroundTruthError`): an empty,
    truncated or non-zip file, a missing required array (listing the arrays present), an unreadable member.
    """
    p = Path(path)
    if not p.is_file():
        raise DatasetNotFoundError(f"{what} {str(p)!r} does not exist")
    if p.stat().st_size == 0:
        raise error(f"{what} {str(p)!r} is empty (0 bytes); expected a .npz archive with {list(required)}")
    out: dict[str, np.ndarray] = {}
    try:
        with np.load(p, allow_pickle=False) as z:
            if not hasattr(z, "files"):
                raise error(f"{what} {str(p)!r} holds a single array, not a .npz archive of {list(required)}")
            missing = [name for name in required if name not in z.files]
            if missing:
                raise error(f"{str(p)!r} has no array {missing[0]!r} (arrays: {z.files}); expected "
                            f"{list(required)}")
            for name in (*required, *(n for n in optional if n in z.files)):
                out[name] = np.asarray(z[name])
    except error:
        raise
    except Exception as exc:  # BadZipFile, zlib.error, EOFError, ValueError (pickled member)...
        raise error(f"cannot read {what} {str(p)!r} as a .npz archive ({type(exc).__name__}: {exc})") from exc
    return out
