"""Reading ground-truth array files (``.npy``, ``.npz``) so that a damaged file is a typed error naming it.

``numpy.load`` fails in many ways on a file that is empty, truncated or not what its name says: ``EOFError``,
``pickle.UnpicklingError`` (or anything else unpickling raises), ``zipfile.BadZipFile``, ``zlib.error``,
``ValueError``. Each becomes a :class:`~placebench.errors.GroundTruthError` naming the file, the array and
what was expected. ``.npz`` members are read inside the same guard, since ``NpzFile`` decompresses lazily.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from placebench.errors import DatasetNotFoundError, GroundTruthError


def read_npy(path: str | os.PathLike[str], *, allow_pickle: bool = False, what: str = "ground truth") -> Any:
    """The array stored in the ``.npy`` file ``path``.

    ``allow_pickle=True`` is for formats that store object arrays (VPR-Bench): only open files you trust.
    Raises :class:`DatasetNotFoundError` (no file) or :class:`GroundTruthError` (anything unreadable).
    """
    p = Path(path)
    if not p.is_file():
        raise DatasetNotFoundError(f"{what} {str(p)!r} does not exist")
    if p.stat().st_size == 0:
        raise GroundTruthError(f"{what} {str(p)!r} is empty (0 bytes); expected a .npy array")
    try:
        return np.load(p, allow_pickle=allow_pickle)
    except Exception as exc:  # unpickling can raise any type; each means "not a readable .npy"
        raise GroundTruthError(f"cannot read {what} {str(p)!r} as a .npy array ({type(exc).__name__}: {exc})") \
            from exc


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
