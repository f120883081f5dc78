"""Predictions made elsewhere, read and checked against an environment's sizes (``placebench score``).

Two formats (:data:`FORMATS`):

``placebench``
    A CSV with a header and one row per query: ``query`` (0-based index into the query traverse),
    ``match`` (a database index, ``-1`` to abstain), ``confidence`` (higher = surer; finite or ``inf``),
    optionally ``candidate`` (the best guess of an abstention, ``-1`` or empty = none; only on rows with
    ``match = -1``) and ``ranking`` (a JSON list of distinct database indices, best first; empty = none).
    Or an ``.npy`` score matrix ``[n_queries, n_db]`` (higher = more alike; a plain numeric array, never a
    pickle) from which all of these are derived: the match is each row's first argmax, the confidence its
    maximum, the ranking its ``ranking_k`` best columns (ties: the lower index first); nothing abstains.
``vprbench``
    VPR-Bench's ``precomputed_data_corrected.npy``: an object array of six entries, query indices, matched
    indices, match scores, per-query score vectors over the database, mean encoding seconds, mean matching
    seconds. It is a pickle, read by :func:`placebench.datasets.gt_files.read_object_npy` (numpy arrays and
    scalars only; anything else is refused with :class:`~placebench.errors.UnsafeFileError`). The match is
    the file's matched index, the confidence its match score, the ranking the ``ranking_k`` best entries of
    the score vector; the two timings are kept as *reported* by the file, never as measured.

Every query of the traverse must appear exactly once. A bad value is refused with
:class:`~placebench.errors.PredictionsError` naming the file, the row (CSV: its line number; arrays: the
row index) and the field: a query index out of range, a missing or duplicated query, a match or ranking
index out of range, a score vector of the wrong length, NaN or ``-inf``.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from placebench.errors import PredictionsError

__all__ = ["FORMATS", "Predictions", "read_predictions"]

CSV_REQUIRED = ("query", "match", "confidence")
CSV_OPTIONAL = ("candidate", "ranking")


@dataclass(frozen=True)
class Predictions:
    """One answer per query, in query order (row ``i`` answers query ``i``).

    Attributes:
        match: int64 ``[n_queries]``, ``-1`` = abstain.
        confidence: float64 ``[n_queries]``, finite or ``+inf``.
        candidate: int64 ``[n_queries]`` (``-1`` = none) or ``None`` when the file has no candidates.
        ranking: one int64 array per query (best first, at most ``ranking_k`` long) or ``None``.
        source: where they come from: ``file``, ``format``, ``sha256``, ``rows`` and, for VPR-Bench files,
            ``reported_timings_s`` (the file's own mean encoding / matching seconds).
    """

    match: np.ndarray
    confidence: np.ndarray
    candidate: np.ndarray | None
    ranking: list[np.ndarray] | None
    source: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.match)


class _Rows:
    """Rows as read (file order), with the label each error names ("line 7", "row 3")."""

    def __init__(self, where: str, n_queries: int) -> None:
        self.where = where
        self.n_queries = n_queries
        self.labels: list[str] = []
        self.query: list[int] = []
        self.match: list[int] = []
        self.confidence: list[float] = []
        self.candidate: list[int] = []
        self.ranking: list[np.ndarray] = []

    def fail(self, label: str, name: str, value: Any, why: str) -> PredictionsError:
        return PredictionsError(f"{self.where} {label}: field {name!r} = {value!r} {why}")


def _int(rows: _Rows, label: str, name: str, value: Any, lo: int, hi: int) -> int:
    """``value`` as an int in ``[lo, hi)`` (a float that is not an integer, a bool or text is refused)."""
    if isinstance(value, str):
        text = value.strip()
        try:
            number = int(text)
        except ValueError:
            raise rows.fail(label, name, value, "is not an integer") from None
    elif isinstance(value, (bool, np.bool_)):
        raise rows.fail(label, name, value, "is not an integer")
    elif isinstance(value, (int, np.integer)):
        number = int(value)
    elif isinstance(value, (float, np.floating)) and math.isfinite(value) and float(value).is_integer():
        number = int(value)
    else:
        raise rows.fail(label, name, value, "is not an integer")
    if not lo <= number < hi:
        raise rows.fail(label, name, value, f"is out of range: expected {lo}..{hi - 1}")
    return number


def _confidence(rows: _Rows, label: str, name: str, value: Any) -> float:
    try:
        number = float(value.strip() if isinstance(value, str) else value)
    except (TypeError, ValueError):
        raise rows.fail(label, name, value, "is not a number") from None
    if isinstance(value, (bool, np.bool_)):
        raise rows.fail(label, name, value, "is not a number")
    if math.isnan(number) or number == -math.inf:
        raise rows.fail(label, name, value, "is NaN or -inf; a confidence must be finite or +inf")
    return number


def _ranking(rows: _Rows, label: str, name: str, value: Any, n_db: int, ranking_k: int) -> np.ndarray:
    items = value
    if isinstance(value, str):
        if not value.strip():
            return np.zeros(0, dtype=np.int64)
        try:
            items = json.loads(value)
        except ValueError:
            raise rows.fail(label, name, value, "is not a JSON list") from None
        if not isinstance(items, list):
            raise rows.fail(label, name, value, "is not a JSON list")
    out = np.array([_int(rows, label, f"{name}[{k}]", v, 0, n_db) for k, v in enumerate(items)], dtype=np.int64)
    if len(np.unique(out)) != out.size:
        raise rows.fail(label, name, value, "repeats a database index")
    return out[:ranking_k]


def _top(scores: np.ndarray, k: int) -> np.ndarray:
    """The ``k`` best columns of one score row, best first (ties: the lower index first)."""
    k = min(int(k), scores.size)
    order = np.lexsort((np.arange(scores.size), -scores))
    return order[:k].astype(np.int64)


def _check_scores(rows: _Rows, label: str, name: str, vector: Any, n_db: int) -> np.ndarray:
    try:
        arr = np.asarray(vector, dtype=np.float64)
    except (TypeError, ValueError):
        raise rows.fail(label, name, type(vector).__name__, "is not a vector of numbers") from None
    if arr.ndim != 1 or arr.size != n_db:
        raise rows.fail(label, name, f"shape {arr.shape}", f"has the wrong length: the database has {n_db} images")
    bad = np.flatnonzero(np.isnan(arr) | (arr == -np.inf))
    if bad.size:
        raise rows.fail(label, f"{name}[{int(bad[0])}]", float(arr[bad[0]]), "is NaN or -inf")
    return arr


def _read_csv(data: bytes, rows: _Rows, n_db: int, ranking_k: int) -> tuple[bool, bool]:
    """Fill ``rows`` from a placebench CSV; whether it has a ranking and a candidate column."""
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise PredictionsError(f"{rows.where} is not UTF-8 text ({exc})") from None
    reader = csv.DictReader(io.StringIO(text))
    header = [h.strip() for h in (reader.fieldnames or [])]
    missing = [c for c in CSV_REQUIRED if c not in header]
    unknown = [c for c in header if c not in (*CSV_REQUIRED, *CSV_OPTIONAL)]
    if missing or unknown:
        raise PredictionsError(f"{rows.where} header {header}: " + "; ".join(
            ([f"lacks the column(s) {missing}"] if missing else []) + ([f"has unknown column(s) {unknown}"]
                                                                       if unknown else []))
            + f" (columns: {', '.join(CSV_REQUIRED)}, optional {', '.join(CSV_OPTIONAL)})")
    reader.fieldnames = header
    for raw in reader:
        label = f"line {reader.line_num}"
        if None in raw or any(v is None for v in raw.values()):
            raise PredictionsError(f"{rows.where} {label}: has {len(raw.get(None) or [])} more or fewer cells "
                                   f"than the header's {len(header)}")
        rows.labels.append(label)
        rows.query.append(_int(rows, label, "query", raw["query"], 0, rows.n_queries))
        rows.match.append(_int(rows, label, "match", raw["match"], -1, n_db))
        rows.confidence.append(_confidence(rows, label, "confidence", raw["confidence"]))
        cand = (raw.get("candidate") or "").strip()
        rows.candidate.append(_int(rows, label, "candidate", cand, -1, n_db) if cand else -1)
        if rows.candidate[-1] >= 0 and rows.match[-1] >= 0:
            raise rows.fail(label, "candidate", cand, "is given on a row that answers (match >= 0); a candidate is "
                                                      "the best guess of an abstention")
        if "ranking" in header:
            rows.ranking.append(_ranking(rows, label, "ranking", raw["ranking"], n_db, ranking_k))
    return "ranking" in header, "candidate" in header


def _read_matrix(path: Path, rows: _Rows, n_db: int, ranking_k: int) -> None:
    try:
        matrix = np.load(path, allow_pickle=False)
    except ValueError as exc:
        raise PredictionsError(f"{rows.where} is not a plain numeric .npy array ({exc}); a VPR-Bench object "
                               "array is --format vprbench") from None
    except OSError as exc:
        raise PredictionsError(f"{rows.where} cannot be read as .npy ({exc})") from None
    if matrix.ndim != 2 or matrix.dtype.kind not in "iuf":
        raise PredictionsError(f"{rows.where}: a score matrix must be a 2-D numeric array [n_queries, n_db], got "
                               f"shape {matrix.shape} dtype {matrix.dtype}")
    if matrix.shape[0] != rows.n_queries:
        raise PredictionsError(f"{rows.where}: the score matrix has {matrix.shape[0]} rows; the query traverse has "
                               f"{rows.n_queries} frames (one row per query, in order)")
    for i in range(matrix.shape[0]):
        label = f"row {i}"
        scores = _check_scores(rows, label, "scores", matrix[i], n_db)
        top = _top(scores, ranking_k)
        rows.labels.append(label)
        rows.query.append(i)
        rows.match.append(int(top[0]))
        rows.confidence.append(float(scores[top[0]]))
        rows.candidate.append(-1)
        rows.ranking.append(top)


def _read_vprbench(path: Path, rows: _Rows, n_db: int, ranking_k: int) -> dict[str, float]:
    from placebench.datasets.gt_files import read_object_npy

    data = read_object_npy(path, what="VPR-Bench predictions")
    if data.ndim != 1 or len(data) != 6:
        raise PredictionsError(f"{rows.where}: a VPR-Bench precomputed_data_corrected.npy holds 6 entries (query "
                               f"indices, matched indices, match scores, score vectors, encoding and matching "
                               f"seconds), got shape {data.shape}")
    queries, matches, scores, vectors = (data[k] for k in range(4))
    n = len(queries) if hasattr(queries, "__len__") else -1
    for k, (name, entry) in enumerate((("matched indices", matches), ("match scores", scores),
                                       ("score vectors", vectors))):
        if not hasattr(entry, "__len__") or len(entry) != n:
            raise PredictionsError(f"{rows.where}: entry {k + 1} ({name}) has "
                                   f"{len(entry) if hasattr(entry, '__len__') else 'no'} rows, entry 0 (query "
                                   f"indices) {n}")
    for i in range(n):
        label = f"row {i}"
        rows.labels.append(label)
        rows.query.append(_int(rows, label, "query index (entry 0)", queries[i], 0, rows.n_queries))
        rows.match.append(_int(rows, label, "matched index (entry 1)", matches[i], 0, n_db))
        rows.confidence.append(_confidence(rows, label, "match score (entry 2)", scores[i]))
        rows.candidate.append(-1)
        rows.ranking.append(_top(_check_scores(rows, label, "score vector (entry 3)", vectors[i], n_db), ranking_k))
    timings = {}
    for k, name in ((4, "encoding_mean"), (5, "matching_mean")):
        value = np.asarray(data[k]).ravel()
        if value.size != 1 or value.dtype.kind not in "iuf" or not math.isfinite(float(value[0])):
            raise PredictionsError(f"{rows.where}: entry {k} ({name.replace('_', ' ')} seconds) must be one finite "
                                   f"number, got {data[k]!r}")
        timings[name] = float(value[0])
    return timings


#: format name -> what it reads (for the CLI's choices and error messages)
FORMATS: dict[str, str] = {
    "placebench": "a CSV (query, match, confidence[, candidate][, ranking]) or an .npy score matrix",
    "vprbench": "VPR-Bench's precomputed_data_corrected.npy",
}


def read_predictions(path: str | Path, *, format: str = "placebench", n_queries: int, n_db: int,
                     ranking_k: int) -> Predictions:
    """Read and check the predictions in ``path`` for a query traverse of ``n_queries`` frames and a database
    of ``n_db`` images (rankings cut to ``ranking_k``, as a live run's answers are); see the module
    docstring for the formats and what is refused."""
    if format not in FORMATS:
        raise PredictionsError(f"unknown predictions format {format!r}; known: {', '.join(FORMATS)}")
    p = Path(path)
    where = f"predictions {str(p)!r}"
    if not p.is_file():
        raise PredictionsError(f"{where}: no such file")
    data = p.read_bytes()
    rows = _Rows(where, n_queries)
    has_ranking, has_candidate, timings = True, False, None
    if format == "vprbench":
        timings = _read_vprbench(p, rows, n_db, ranking_k)
    elif p.suffix.lower() == ".npy":
        _read_matrix(p, rows, n_db, ranking_k)
    else:
        has_ranking, has_candidate = _read_csv(data, rows, n_db, ranking_k)
    order = _check_coverage(rows, n_queries)
    pick: Callable[[Sequence[Any]], list[Any]] = lambda values: [values[k] for k in order]  # noqa: E731
    source: dict[str, Any] = {"file": str(p), "format": format, "sha256": hashlib.sha256(data).hexdigest(),
                              "rows": len(order)}
    if timings is not None:
        source["reported_timings_s"] = timings
    return Predictions(match=np.array(pick(rows.match), dtype=np.int64),
                       confidence=np.array(pick(rows.confidence), dtype=np.float64),
                       candidate=np.array(pick(rows.candidate), dtype=np.int64) if has_candidate else None,
                       ranking=pick(rows.ranking) if has_ranking else None, source=source)


def _check_coverage(rows: _Rows, n_queries: int) -> list[int]:
    """The row of each query ``0..n_queries-1``; a duplicated or missing query is refused."""
    seen: dict[int, int] = {}
    for k, q in enumerate(rows.query):  # each already in [0, n_queries)
        if q in seen:
            raise rows.fail(rows.labels[k], "query", q, f"is a duplicate: {rows.labels[seen[q]]} already answers it")
        seen[q] = k
    if len(seen) != n_queries:
        missing = [q for q in range(n_queries) if q not in seen]
        raise PredictionsError(f"{rows.where}: {len(missing)} of {n_queries} queries have no row (missing field "
                               f"'query' = {missing[:10]}{' ...' if len(missing) > 10 else ''}); every query of "
                               "the traverse must be answered once (match -1 abstains)")
    return [seen[q] for q in range(n_queries)]
