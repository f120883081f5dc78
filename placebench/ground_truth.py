"""`GroundTruth`: for each query, the database indices that count as the same place.

Each query has a *hard* positive set (an answer in it is correct) and optionally a wider *soft* set (a
superset of the hard one, e.g. VPR_Tutorial's ``GTsoft``: answers there are not punished in training or
in soft evaluations). Either may be empty: "this place is not in the database".

Storage is CSR-like (one offsets array and one indices array per set), so 250,000 queries cost two numpy
arrays, not 250,000 Python objects.

Dense matrices follow VPR_Tutorial's axis order: ``[n_db, n_queries]`` boolean, ``M[j, i]`` is true when
database image ``j`` is a positive of query ``i``.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence
from typing import Any

import numpy as np

from placebench.errors import GroundTruthError

#: the largest position or radius magnitude accepted, in metres (a million km: far beyond any UTM or local
#: metric frame, and far below where squared distances overflow float64)
MAX_METRES = 1e9


# --- validation, one function per kind of input (importers reuse them with ``what`` naming the file) -----
def check_radius(value: Any, what: str = "radius") -> float:
    """``value`` as a radius in metres: a real number (not a bool, not a string), finite, ``> 0`` and at most
    :data:`MAX_METRES`; else :class:`GroundTruthError` naming ``what`` and the value."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise GroundTruthError(f"{what} must be a number of metres > 0, got {type(value).__name__} {value!r}")
    r = float(value)
    if not math.isfinite(r) or not 0 < r <= MAX_METRES:
        raise GroundTruthError(f"{what} must be > 0 and finite (metres, at most {MAX_METRES:g}), got {value!r}")
    return r


def check_positions(value: Any, what: str = "positions") -> np.ndarray:
    """``value`` as a non-empty ``[N, D]`` float64 array of finite metres with ``|x| <= MAX_METRES``."""
    try:
        arr = np.asarray(value) if not isinstance(value, (str, bytes)) else np.asarray([value])
    except (TypeError, ValueError) as exc:  # ragged nesting
        raise GroundTruthError(f"{what} must be a non-empty [N, D] array of metres, got {value!r:.60}") from exc
    if arr.dtype.kind not in "iuf":
        try:
            if arr.dtype.kind in "bUSV":
                raise TypeError(arr.dtype)
            arr = arr.astype(np.float64)
        except (TypeError, ValueError) as exc:
            raise GroundTruthError(f"{what} must be numbers (metres), got dtype {arr.dtype}") from exc
    arr = arr.astype(np.float64, copy=False)
    if arr.ndim != 2 or arr.shape[0] == 0 or arr.shape[1] == 0:
        raise GroundTruthError(f"{what} must be a non-empty [N, D] array, got shape {arr.shape}")
    bad = np.flatnonzero(~np.isfinite(arr).all(axis=1))
    if bad.size:
        raise GroundTruthError(f"{what} contain NaN or inf (first at row {int(bad[0])}: {arr[bad[0]].tolist()}); "
                               f"expected finite metres")
    big = np.flatnonzero((np.abs(arr) > MAX_METRES).any(axis=1))
    if big.size:
        raise GroundTruthError(f"{what}: row {int(big[0])} is {arr[big[0]].tolist()}, beyond +-{MAX_METRES:g} m; "
                               f"expected metres in a UTM or local metric frame")
    return arr


def check_indicator_matrix(value: Any, what: str = "ground-truth matrix",
                           shape: tuple[int, int] | None = None) -> np.ndarray:
    """``value`` as a boolean ``[n_db, n_queries]`` matrix: booleans, or numbers that are exactly 0 or 1.

    NaN, 0.5, 2 or -1 are refused (naming the first such entry) rather than read as "true", which would make
    every database image a positive.
    """
    arr = np.asarray(value)
    if arr.ndim != 2:
        raise GroundTruthError(f"{what} must be 2-D [n_db, n_queries], got shape {arr.shape}")
    if shape is not None and arr.shape != tuple(shape):
        raise GroundTruthError(f"{what} has shape {arr.shape}, expected {tuple(shape)}")
    if arr.dtype.kind == "b":
        return arr
    if arr.dtype.kind not in "iuf":
        raise GroundTruthError(f"{what} must hold booleans or 0/1, got dtype {arr.dtype}")
    bad = np.argwhere(~((arr == 0) | (arr == 1)))
    if bad.size:
        j, i = (int(v) for v in bad[0])
        raise GroundTruthError(f"{what}[{j}, {i}] (database {j}, query {i}) is {arr[j, i]!r}; expected 0 or 1 "
                               f"({len(bad)} such entr{'y' if len(bad) == 1 else 'ies'})")
    return arr.astype(bool)


def check_index(value: Any, what: str, n: int) -> int:
    """``value`` as one index in ``[0, n)``: an integer, or an integer-valued float; never a bool or a string."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value.item()
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise GroundTruthError(f"{what} must be an integer index in [0, {n}), got {type(value).__name__} {value!r}")
    f = float(value)
    if not math.isfinite(f) or f != round(f) or not 0 <= f < n:
        raise GroundTruthError(f"{what} {value!r} is outside [0, {n}) or not an integer")
    return int(f)


def _holds_bool(value: Any) -> bool:
    """Whether a list / tuple holds a bool (numpy would silently turn ``[1, True]`` into ``[1, 1]``)."""
    return isinstance(value, (list, tuple)) and any(isinstance(v, (bool, np.bool_)) for v in value)


def check_indices(value: Any, what: str, n: int) -> np.ndarray:
    """``value`` (one index, or a flat list / array of them, possibly empty) as int64 indices in ``[0, n)``."""
    if value is None or isinstance(value, (str, bytes, dict)):
        raise GroundTruthError(f"{what} must be an index or a list of indices in [0, {n}), got "
                               f"{type(value).__name__} {value!r}")
    if _holds_bool(value):
        raise GroundTruthError(f"{what} must be integer indices in [0, {n}), got a bool in {value!r:.60}")
    try:
        arr = np.asarray(value)
    except (TypeError, ValueError) as exc:
        raise GroundTruthError(f"{what} must be a flat list of indices in [0, {n}), got {value!r}") from exc
    if arr.ndim > 1 and arr.size > 0:
        raise GroundTruthError(f"{what} must be a flat list of indices, got an array of shape {arr.shape}")
    flat = arr.ravel()
    if flat.dtype.kind == "O":
        return np.array([check_index(v, f"{what} entry {k}", n) for k, v in enumerate(flat)], dtype=np.int64)
    if flat.size == 0:
        return np.zeros(0, dtype=np.int64)
    if flat.dtype.kind not in "iuf":
        raise GroundTruthError(f"{what} must be integer indices in [0, {n}), got {flat[:5].tolist()} "
                               f"(dtype {flat.dtype})")
    f = flat.astype(np.float64)
    bad = np.flatnonzero(~np.isfinite(f) | (f != np.round(f)) | (f < 0) | (f >= n))
    if bad.size:
        raise GroundTruthError(f"{what} {flat[bad[0]].item()!r} is outside [0, {n}) or not an integer")
    return f.astype(np.int64)


def _to_csr(lists: Sequence[Sequence[int] | np.ndarray], n_db: int, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Validate per-query index lists and pack them as (offsets, indices), each row sorted and unique.

    Vectorised over all queries (one concatenation, one range check, one sort only when needed), so 250,000
    queries cost well under a second.
    """
    n = len(lists)
    arrays = []
    for i, item in enumerate(lists):
        try:
            if _holds_bool(item):
                raise TypeError("bool entries")
            a = np.asarray(item if item is not None else [])
        except (TypeError, ValueError) as exc:
            raise GroundTruthError(f"{what} positives of query {i} must be a flat list of integer indices, got "
                                   f"{item!r}") from exc
        if a.size and a.dtype.kind in "bUSV":
            raise GroundTruthError(f"{what} positives of query {i} must be integer indices, got "
                                   f"{a.ravel()[:5].tolist()} (dtype {a.dtype})")
        arrays.append(a.ravel())
    lengths = np.fromiter((a.size for a in arrays), dtype=np.int64, count=n)
    flat = np.concatenate(arrays) if n and lengths.sum() else np.zeros(0, dtype=np.int64)
    rows = np.repeat(np.arange(n, dtype=np.int64), lengths)
    if flat.dtype.kind not in "iu":
        try:
            f = np.array([float(v) if not isinstance(v, (bool, np.bool_, str, bytes)) else np.nan for v in flat],
                         dtype=np.float64) if flat.dtype.kind == "O" else flat.astype(np.float64)
        except (TypeError, ValueError) as exc:
            raise GroundTruthError(f"{what} positives must be integer indices, got dtype {flat.dtype}") from exc
        bad = np.flatnonzero(~np.isfinite(f) | (f != np.round(f)))
        if bad.size:
            i = int(rows[bad[0]])
            raise GroundTruthError(f"{what} positives of query {i} must be integer indices, got "
                                   f"{f[rows == i][:5]}")
        bad = np.flatnonzero((f < 0) | (f >= n_db))  # before the cast, which would wrap huge values
        if bad.size:
            raise GroundTruthError(f"{what} positive {f[bad[0]]:g} of query {int(rows[bad[0]])} is outside the "
                                   f"database index range [0, {n_db})")
        flat = f.astype(np.int64)
    elif flat.dtype.kind == "u" and flat.size and int(flat.max()) >= n_db:
        j = int(np.argmax(flat >= n_db))
        raise GroundTruthError(f"{what} positive {int(flat[j])} of query {int(rows[j])} is outside the database "
                               f"index range [0, {n_db})")
    else:
        flat = flat.astype(np.int64, copy=False)
    bad = np.flatnonzero((flat < 0) | (flat >= n_db))
    if bad.size:
        raise GroundTruthError(f"{what} positive {int(flat[bad[0]])} of query {int(rows[bad[0]])} is outside the "
                               f"database index range [0, {n_db})")
    if flat.size > 1 and not np.all((np.diff(flat) > 0) | (np.diff(rows) != 0)):
        order = np.lexsort((flat, rows))
        flat, rows = flat[order], rows[order]
        keep = np.ones(flat.size, dtype=bool)
        keep[1:] = (flat[1:] != flat[:-1]) | (rows[1:] != rows[:-1])
        flat, rows = flat[keep], rows[keep]
    offsets = np.zeros(n + 1, dtype=np.int64)
    np.cumsum(np.bincount(rows, minlength=n), out=offsets[1:])
    return offsets, np.ascontiguousarray(flat)


def _windows_csr(centres: np.ndarray, tol: int, n_db: int) -> tuple[np.ndarray, np.ndarray]:
    """CSR of ``[c - tol, c + tol] ∩ [0, n_db)`` per centre (empty where ``c < 0``), without a Python loop."""
    lo = np.clip(centres - tol, 0, n_db)
    hi = np.clip(centres + tol + 1, 0, n_db)
    lengths = np.where(centres >= 0, hi - lo, 0)
    offsets = np.zeros(centres.size + 1, dtype=np.int64)
    np.cumsum(lengths, out=offsets[1:])
    within = np.arange(offsets[-1], dtype=np.int64) - np.repeat(offsets[:-1], lengths)
    return offsets, np.repeat(lo, lengths) + within


class GroundTruth:
    """Positive database indices per query (hard, and optionally soft ⊇ hard)."""

    def __init__(self, hard: Sequence[Sequence[int] | np.ndarray], n_db: int,
                 soft: Sequence[Sequence[int] | np.ndarray] | None = None, *, rule: str = "explicit") -> None:
        if int(n_db) <= 0:
            raise GroundTruthError(f"ground truth needs a non-empty database, got n_db={n_db}")
        self.n_db = int(n_db)
        self.rule = rule
        self._hard = _to_csr(hard, self.n_db, "hard")
        self._soft = None
        if soft is not None:
            if len(soft) != len(hard):
                raise GroundTruthError(f"soft ground truth has {len(soft)} queries, hard has {len(hard)}")
            self._soft = _to_csr(soft, self.n_db, "soft")
            self._check_soft_includes_hard()

    @classmethod
    def _from_csr(cls, hard: tuple[np.ndarray, np.ndarray], n_db: int,
                  soft: tuple[np.ndarray, np.ndarray] | None, rule: str) -> GroundTruth:
        """Wrap already valid CSR arrays (rows sorted and unique, indices in range) without re-validating."""
        gt = cls.__new__(cls)
        gt.n_db, gt.rule, gt._hard, gt._soft = int(n_db), rule, hard, soft
        if soft is not None:
            gt._check_soft_includes_hard()
        return gt

    def _check_soft_includes_hard(self) -> None:
        assert self._soft is not None
        keys = []
        for offsets, indices in (self._hard, self._soft):
            rows = np.repeat(np.arange(offsets.size - 1, dtype=np.int64), np.diff(offsets))
            keys.append(rows * self.n_db + indices)
        # both key arrays are sorted (rows ascending, indices sorted within a row): a binary search suffices
        pos = np.minimum(np.searchsorted(keys[1], keys[0]), max(keys[1].size - 1, 0))
        found = keys[1][pos] == keys[0] if keys[1].size else np.zeros(keys[0].size, dtype=bool)
        missing = np.flatnonzero(~found)
        if missing.size:
            i = int(keys[0][missing[0]] // self.n_db)
            raise GroundTruthError(f"soft positives of query {i} must include its hard positives")

    # --- builders -----------------------------------------------------------------------------------
    @classmethod
    def from_lists(cls, hard: Sequence[Sequence[int]], n_db: int, soft: Sequence[Sequence[int]] | None = None,
                   ) -> GroundTruth:
        """Explicit positive lists, one per query (empty = no positive)."""
        return cls(hard, n_db, soft, rule="explicit")

    @classmethod
    def from_tolerance(cls, n_queries: int, n_db: int, tolerance: int, *,
                       mapping: Sequence[int] | np.ndarray | None = None,
                       soft_tolerance: int | None = None) -> GroundTruth:
        """Positives of query i: ``[m_i - tol, m_i + tol] ∩ [0, n_db)``.

        ``m_i = mapping[i]`` (``-1`` = no match), or ``m_i = i`` for frame-aligned traverses, which then
        need ``n_queries == n_db``... unless a mapping is given.
        """
        for name, value in (("tolerance", tolerance), ("soft_tolerance", soft_tolerance)):
            if value is not None and (isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral)):
                raise GroundTruthError(f"{name} must be an integer number of frames, got {type(value).__name__} "
                                       f"{value!r}")
        if tolerance < 0 or (soft_tolerance is not None and soft_tolerance < tolerance):
            raise GroundTruthError(f"tolerance must be >= 0 and soft_tolerance >= tolerance, got "
                                   f"{tolerance} and {soft_tolerance}")
        if mapping is None:
            if n_queries != n_db:
                raise GroundTruthError(f"frame-aligned ground truth needs as many queries as database images, "
                                       f"got {n_queries} and {n_db}; pass an explicit mapping")
            centres = np.arange(n_queries, dtype=np.int64)
        else:
            try:
                raw = np.asarray(mapping).ravel()
            except (TypeError, ValueError) as exc:
                raise GroundTruthError(f"mapping must be a flat list of database indices, got {mapping!r}") from exc
            if raw.size and raw.dtype.kind not in "iuf":
                raise GroundTruthError(f"mapping must hold integer database indices (-1 = no match), got "
                                       f"{raw[:5].tolist()} (dtype {raw.dtype})")
            if raw.dtype.kind not in "iu":
                as_float = raw.astype(np.float64)
                if not np.all(np.isfinite(as_float) & (as_float == np.round(as_float))):
                    raise GroundTruthError(f"mapping must hold integer database indices (-1 = no match), got "
                                           f"{raw[:5]}")
            centres = raw.astype(np.int64)
            if centres.size != n_queries:
                raise GroundTruthError(f"mapping has {centres.size} entries for {n_queries} queries")
            bad = np.flatnonzero((centres < -1) | (centres >= n_db))
            if bad.size:
                raise GroundTruthError(f"mapping of query {int(bad[0])} is {int(centres[bad[0]])}, outside "
                                       f"[0, {n_db}) (use -1 for no match)")

        if int(n_db) <= 0:
            raise GroundTruthError(f"ground truth needs a non-empty database, got n_db={n_db}")
        soft = _windows_csr(centres, int(soft_tolerance), int(n_db)) if soft_tolerance is not None else None
        gt = cls._from_csr(_windows_csr(centres, int(tolerance), int(n_db)), n_db, soft,
                           rule=f"tolerance={tolerance}")
        gt.centres = centres
        return gt

    @classmethod
    def from_radius(cls, query_positions: np.ndarray, db_positions: np.ndarray, radius: float, *,
                    soft_radius: float | None = None) -> GroundTruth:
        """Positives of query i: database images within ``radius`` metres (Euclidean, ``<=``).

        Uses scipy's KD-tree. Positions are ``[N, 2]`` (east, north) and must be finite.
        """
        from scipy.spatial import cKDTree

        q = check_positions(query_positions, "query positions")
        d = check_positions(db_positions, "database positions")
        if q.shape[1] != d.shape[1]:
            raise GroundTruthError(f"query positions have {q.shape[1]} coordinates, database positions "
                                   f"{d.shape[1]}; expected the same frame")
        radius = check_radius(radius, "radius")
        if soft_radius is not None:
            soft_radius = check_radius(soft_radius, "soft_radius")
            if soft_radius < radius:
                raise GroundTruthError(f"radius must be > 0 and soft_radius >= radius, got {radius}, {soft_radius}")
        tree = cKDTree(d)
        hard = tree.query_ball_point(q, r=radius)
        soft = tree.query_ball_point(q, r=soft_radius) if soft_radius is not None else None
        return cls(hard, len(d), soft, rule=f"radius={radius:g}m")

    @classmethod
    def from_matrix(cls, hard: np.ndarray, soft: np.ndarray | None = None) -> GroundTruth:
        """From dense boolean ``[n_db, n_queries]`` matrices (VPR_Tutorial's ``GThard`` / ``GTsoft``)."""
        hard = check_indicator_matrix(hard, "ground-truth matrix")
        if soft is not None:
            soft = np.asarray(soft)
            if soft.shape != hard.shape:
                raise GroundTruthError(f"GTsoft shape {soft.shape} differs from GThard shape {hard.shape}")
            soft = check_indicator_matrix(soft, "soft ground-truth matrix") | hard  # soft includes hard
        h = [np.flatnonzero(hard[:, i]) for i in range(hard.shape[1])]
        s = [np.flatnonzero(soft[:, i]) for i in range(soft.shape[1])] if soft is not None else None
        return cls(h, hard.shape[0], s, rule="matrix")

    # --- queries ------------------------------------------------------------------------------------
    @property
    def n_queries(self) -> int:
        return len(self._hard[0]) - 1

    def __len__(self) -> int:
        return self.n_queries

    @property
    def has_soft(self) -> bool:
        return self._soft is not None

    def positives(self, i: int, *, soft: bool = False) -> np.ndarray:
        """Sorted int64 database indices that are positives of query ``i`` (soft set if ``soft``)."""
        if not 0 <= int(i) < self.n_queries:
            raise IndexError(f"query index {i} outside [0, {self.n_queries})")
        offsets, indices = self._soft if (soft and self._soft is not None) else self._hard
        return indices[offsets[i]:offsets[i + 1]]

    def all_positives(self, *, soft: bool = False) -> list[np.ndarray]:
        return [self.positives(i, soft=soft) for i in range(self.n_queries)]

    def has_positive(self) -> np.ndarray:
        """Boolean ``[n_queries]``: whether query i has at least one hard positive."""
        return np.diff(self._hard[0]) > 0

    def to_matrix(self, *, soft: bool = False) -> np.ndarray:
        """Dense boolean ``[n_db, n_queries]`` matrix (VPR_Tutorial's axis order)."""
        m = np.zeros((self.n_db, self.n_queries), dtype=bool)
        offsets, indices = self._soft if (soft and self._soft is not None) else self._hard
        cols = np.repeat(np.arange(self.n_queries), np.diff(offsets))
        m[indices, cols] = True
        return m

    def subset(self, query_indices: Sequence[int] | np.ndarray) -> GroundTruth:
        """Ground truth of the queries at ``query_indices`` (same database)."""
        idx = np.asarray(query_indices, dtype=np.int64)
        soft = [self.positives(i, soft=True) for i in idx] if self.has_soft else None
        return GroundTruth([self.positives(i) for i in idx], self.n_db, soft, rule=self.rule)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, GroundTruth):
            return NotImplemented
        same = (self.n_db == other.n_db and self.n_queries == other.n_queries
                and all(np.array_equal(a, b) for a, b in zip(self._hard, other._hard)))
        if self.has_soft != other.has_soft:
            return False
        if self.has_soft:
            same = same and all(np.array_equal(a, b) for a, b in zip(self._soft, other._soft))  # type: ignore[arg-type]
        return same

    def __repr__(self) -> str:
        return (f"GroundTruth(n_queries={self.n_queries}, n_db={self.n_db}, rule={self.rule!r}, "
                f"with_positive={int(self.has_positive().sum())}, soft={self.has_soft})")
