"""Reading NetVLAD's ``dbStruct`` ``.mat`` files (Pittsburgh 30k/250k, Tokyo 24/7) with scipy.io.

A dbStruct is a MATLAB struct saved in a ``.mat`` file (format v5) under the variable ``dbStruct``, with
the fields (read by name, not by position):

- ``whichSet``: ``'train'``, ``'val'`` or ``'test'``;
- ``dbImageFns`` / ``qImageFns``: cell arrays of image paths, relative to the database / query folder;
- ``utmDb`` / ``utmQ``: ``2 x N`` UTM easting/northing in metres (``N x 2`` is accepted too);
- ``numImages`` / ``numQueries``: the counts (checked against the lists when present);
- ``posDistThr`` (25 m), ``posDistSqThr`` (625 m²), ``nonTrivPosDistSqThr`` (100 m²: training positives);
- Tokyo 24/7 only: ``dbTimeStamp`` / ``qTimeStamp``.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from placebench.errors import DatasetNotFoundError, GroundTruthError, MetadataError
from placebench.ground_truth import check_positions


@dataclass(frozen=True)
class DbStruct:
    """The content of one dbStruct, positions as ``[N, 2]`` float64 (east, north)."""

    which_set: str
    db_images: list[str]
    utm_db: np.ndarray
    q_images: list[str]
    utm_q: np.ndarray
    pos_dist_thr: float | None
    non_triv_pos_dist_sq_thr: float | None
    db_timestamps: np.ndarray | None = None
    q_timestamps: np.ndarray | None = None


def _names(value: object, field: str, path: str) -> list[str]:
    if isinstance(value, str):
        return [value]
    arr = np.asarray(value, dtype=object).ravel()
    out = []
    for i, v in enumerate(arr):
        while isinstance(v, np.ndarray) and v.size == 1:  # nested 1x1 cells
            v = v.ravel()[0]
        if not isinstance(v, str):
            raise MetadataError(f"{path}: dbStruct.{field}[{i}] must be a file name string, got {type(v).__name__}")
        out.append(v)
    return out


def _utm(value: object, n: int, field: str, path: str) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise MetadataError(f"{path}: dbStruct.{field} must be a numeric 2 x N array") from exc
    if arr.ndim == 1 and arr.size == 2 and n == 1:
        arr = arr.reshape(2, 1)
    if arr.ndim == 2 and arr.shape == (2, n):
        arr = arr.T
    if arr.ndim != 2 or arr.shape != (n, 2):
        raise GroundTruthError(f"{path}: dbStruct.{field} has shape {arr.shape}, expected 2 x {n} (one UTM "
                               f"position per image of the matching file list)")
    try:
        return np.ascontiguousarray(check_positions(arr, f"{path}: dbStruct.{field} (one row per image)"))
    except GroundTruthError as exc:
        raise MetadataError(str(exc)) from None


def _scalar(d: dict, field: str, path: str) -> float | None:
    if field not in d:
        return None
    try:
        v = np.asarray(d[field], dtype=np.float64).ravel()
    except (TypeError, ValueError) as exc:
        raise MetadataError(f"{path}: dbStruct.{field} must be a number, got {d[field]!r:.60}") from exc
    if v.size > 1:
        raise MetadataError(f"{path}: dbStruct.{field} must be one number, got {v.size} values")
    return float(v[0]) if v.size else None


def read_dbstruct(path: str | os.PathLike[str]) -> DbStruct:
    """Read and check a NetVLAD dbStruct ``.mat`` file.

    Raises :class:`DatasetNotFoundError` (no file), :class:`MetadataError` (not a v5 ``.mat``, no
    ``dbStruct`` variable, a missing field) and :class:`GroundTruthError` (counts and positions disagree).
    """
    import scipy.io

    p = Path(path)
    if not p.is_file():
        raise DatasetNotFoundError(f"dbStruct file {str(p)!r} does not exist")
    try:
        mat = scipy.io.loadmat(p, simplify_cells=True)
    except NotImplementedError as exc:  # v7.3 (HDF5)
        raise MetadataError(f"{str(p)!r} is a MATLAB v7.3 (HDF5) file; scipy.io reads v5 only. Re-save it with "
                            f"save(..., '-v7') in MATLAB/Octave") from exc
    except Exception as exc:
        raise MetadataError(f"cannot read {str(p)!r} as a MATLAB .mat file: {exc}") from exc
    if "dbStruct" not in mat or not isinstance(mat["dbStruct"], dict):
        found = sorted(k for k in mat if not k.startswith("__"))
        raise MetadataError(f"{str(p)!r} has no struct variable 'dbStruct' (variables: {found})")
    d = mat["dbStruct"]
    for field in ("dbImageFns", "utmDb", "qImageFns", "utmQ"):
        if field not in d:
            raise MetadataError(f"{str(p)!r}: dbStruct has no field {field!r} (fields: {sorted(d)})")
    where = str(p)
    db = _names(d["dbImageFns"], "dbImageFns", where)
    q = _names(d["qImageFns"], "qImageFns", where)
    for field, names in (("numImages", db), ("numQueries", q)):
        n = _scalar(d, field, where)
        if n is not None and (not np.isfinite(n) or int(n) != len(names)):
            raise GroundTruthError(f"{where}: dbStruct.{field} = {int(n)} but the file list has {len(names)} names")
    if not db or not q:
        raise MetadataError(f"{where}: dbStruct lists {len(db)} database and {len(q)} query images; need both")
    ts = {}
    for field, n in (("dbTimeStamp", len(db)), ("qTimeStamp", len(q))):
        if field in d:
            try:
                t = np.asarray(d[field], dtype=np.float64).ravel()
            except (TypeError, ValueError) as exc:
                raise MetadataError(f"{where}: dbStruct.{field} must be numeric timestamps") from exc
            if t.size != n:
                raise MetadataError(f"{where}: dbStruct.{field} has {t.size} values for {n} images")
            ts[field] = t
    return DbStruct(
        which_set=str(d.get("whichSet", "")), db_images=db, utm_db=_utm(d["utmDb"], len(db), "utmDb", where),
        q_images=q, utm_q=_utm(d["utmQ"], len(q), "utmQ", where), pos_dist_thr=_scalar(d, "posDistThr", where),
        non_triv_pos_dist_sq_thr=_scalar(d, "nonTrivPosDistSqThr", where),
        db_timestamps=ts.get("dbTimeStamp"), q_timestamps=ts.get("qTimeStamp"))


def write_dbstruct(path: str | os.PathLike[str], *, which_set: str, db_images: list[str], utm_db: np.ndarray,
                   q_images: list[str], utm_q: np.ndarray, pos_dist_thr: float = 25.0,
                   non_triv_pos_dist_sq_thr: float = 100.0) -> None:
    """Write a dbStruct ``.mat`` in NetVLAD's layout (``2 x N`` UTM, column cell arrays): for tests and for
    converting other sources to the format."""
    import scipy.io

    def cells(names: list[str]) -> np.ndarray:
        arr = np.empty((len(names), 1), dtype=object)
        for i, n in enumerate(names):
            arr[i, 0] = n
        return arr

    struct = {"whichSet": which_set, "dbImageFns": cells(db_images), "utmDb": np.asarray(utm_db, float).T,
              "qImageFns": cells(q_images), "utmQ": np.asarray(utm_q, float).T,
              "numImages": float(len(db_images)), "numQueries": float(len(q_images)),
              "posDistThr": float(pos_dist_thr), "posDistSqThr": float(pos_dist_thr) ** 2,
              "nonTrivPosDistSqThr": float(non_triv_pos_dist_sq_thr)}
    scipy.io.savemat(os.fspath(path), {"dbStruct": struct})
