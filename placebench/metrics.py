"""Every placebench metric, exactly defined (pure numpy; no torch).

Benchmarks in visual place recognition disagree on what "recall" means and on how queries without ground
truth count. Here each name means exactly one formula, stated in its docstring, and every function takes
keyword-only arguments so two conventions cannot be swapped by argument order.

Inputs, per query ``i`` (one row per step; a query index may repeat across episodes):

- ``answers[i]``: the database index the localizer answered, or ``-1`` for "abstain" (``ABSTAIN``);
- optionally ``candidates[i]``: for an abstention, the database index it would have answered (its best
  guess, :attr:`placebench.Answer.candidate`), ``-1`` for none; always ``-1`` where ``answers[i] >= 0``;
- ``confidences[i]``: higher = surer; finite or ``+inf`` ("surest", e.g. the paper's uniqueness ratio
  when the second-best score is 0). ``NaN`` and ``-inf`` raise :class:`MetricInputError`;
- ``positives[i]``: the database indices that count as the same place (possibly empty: "this place is not
  in the database");
- optionally ``rankings[i]``: ranked candidate database indices, best first (for Recall@K).

Outcomes follow the paper's Table 10 (ALGORITHMS.md section 8):

======================  ==================  ==================
\\                       query has positive  no positive
======================  ==================  ==================
answered, in positives  TP                  --
answered, not in them   FP                  FP
abstained               FN                  TN
======================  ==================  ==================

A wrong answer counts once, as FP only. Hence two recalls: ``recall_paper = TP / (TP + FN)`` (only
abstentions are misses; it can exceed precision) and the VPR literature's ``recall = TP / Q+`` where ``Q+``
is the number of queries with at least one positive (a wrong answer is a miss too). When every query has a
positive, ``Q+ = Q >= TP + FP`` so ``recall <= precision``; ``recall_paper`` has no such bound.

Rates over empty sets: every ratio ``0 / 0`` is reported as ``0.0``, as sklearn's ``zero_division=0``
does ("no credit without evidence"): precision with nothing answered, a recall with no query that has a
positive, F1 when ``P + R = 0``, scene precision with no labelled image. So a localizer that never answers
scores 0 on every summary number, and a 0 can mean "empty set"; the counts (``n_answered``,
``n_with_positive``, ``scene_n_labelled``) tell the two apart. The only exception is the PR curve's anchor
point (recall 0, precision 1), which the curve definition fixes and which is never reported as a summary.

Undefined values: a number the data cannot decide is ``NaN``, never a stand-in. Today that is Recall@K
when some query's ranking is shorter than ``min(K, n_db)`` and holds none of its positives (see
:func:`recall_at_k`); :func:`recall_at_k_with_reasons` gives the reason, and reports store it beside the
value.

Curve and operating point: the *guess* of query ``i`` is ``g[i] = answers[i]`` when it answered, else
``candidates[i]`` (``-1``: no guess). The PR curve and every number read off it (``max_f1``, ``auprc``,
``recall_at_100p``, ``precision_at_top``, ``extended_precision`` and their ``_paper`` forms) sweep the
confidence threshold over every query with a guess, so a thresholded localizer that abstains *with its
candidate* (the unified pipeline at its default ``mu = 1.2``) gets the same whole curve as a run that
answers everything (``mu = 0``). The localizer's own decisions (``answers``) are the **operating point**:
``precision``, ``recall``, ``recall_paper``, ``f1``, ``f1_paper`` and the outcome counts, also reported
under the names ``operating_precision``, ``operating_recall``, ``operating_recall_paper`` and
``operating_f1`` so they read as the point beside the curve. An abstention with no candidate (``g[i] =
-1``) can never become a prediction, so the curve then stops at the localizer's own threshold:
``n_no_guess`` counts those abstentions, and a report's ``curve_complete`` is ``n_no_guess == 0``.
:func:`operating_point` reads another point off the same guesses ("keep ``confidence > threshold``").
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from placebench.errors import MetricInputError, UnknownNameError

#: The answer value meaning "abstain" ("I don't know").
ABSTAIN = -1

#: Outcome labels, as stored in reports.
OUTCOMES = ("TP", "FP", "FN", "TN")

DEFAULT_RECALL_KS = (1, 5, 10, 20)
#: the operating-point numbers also reported as ``operating_<name>`` (see the module docstring)
OPERATING_NAMES = ("precision", "recall", "recall_paper", "f1")
DEFAULT_SCENE_KS = (1, 3, 5)


# --- input validation -----------------------------------------------------------------------------------
def _ratio(num: float, den: float) -> float:
    """``num / den``, with ``0 / 0 := 0`` (see the module docstring)."""
    return float(num) / float(den) if den else 0.0


def _f1(p: float, r: float) -> float:
    """Harmonic mean ``2 P R / (P + R)``, ``0`` when ``P + R = 0``."""
    return 2.0 * p * r / (p + r) if (p + r) > 0 else 0.0


def _int_vector(values: Any, what: str) -> np.ndarray:
    arr = np.asarray(values)
    if arr.ndim != 1:
        arr = arr.ravel() if arr.ndim == 0 else arr
        if arr.ndim != 1:
            raise MetricInputError(f"{what} must be a 1-D array, got shape {arr.shape}")
    if arr.size == 0:
        return np.zeros(0, dtype=np.int64)
    if arr.dtype == bool or not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise MetricInputError(f"{what} must hold integer indices, got dtype {arr.dtype}")
    if np.issubdtype(arr.dtype, np.floating):
        bad = ~np.isfinite(arr) | (arr != np.round(arr))
        if bad.any():
            j = int(np.flatnonzero(bad)[0])
            raise MetricInputError(f"{what}[{j}] = {arr[j]!r} is not an integer index")
    return arr.astype(np.int64)


def _check_n_db(n_db: int | None) -> int | None:
    if n_db is None:
        return None
    if int(n_db) != n_db or int(n_db) <= 0:
        raise MetricInputError(f"n_db must be a positive integer, got {n_db!r}")
    return int(n_db)


def _answers(answers: Any, n_db: int | None) -> np.ndarray:
    a = _int_vector(answers, "answers")
    bad = np.flatnonzero((a < ABSTAIN) | ((a >= n_db) if n_db is not None else False))
    if bad.size:
        j = int(bad[0])
        rng = f"[0, {n_db})" if n_db is not None else "[0, n_db)"
        raise MetricInputError(f"answers[{j}] = {int(a[j])} is neither -1 (abstain) nor a database index in {rng}")
    return a


def _guesses(answers: np.ndarray, candidates: Any, n_db: int | None) -> np.ndarray:
    """The guess per query: the answer where answered, else the candidate (``-1``: none); validates
    ``candidates`` (``None`` = no query names one): one per answer, ``-1`` or a database index, and ``-1``
    wherever the query was answered."""
    if candidates is None:
        return answers
    c = _int_vector(candidates, "candidates")
    if c.size != answers.size:
        raise MetricInputError(f"candidates has {c.size} entries but answers has {answers.size}; expected one "
                               "per query (-1 = no candidate)")
    bad = np.flatnonzero((c < ABSTAIN) | ((c >= n_db) if n_db is not None else False))
    if bad.size:
        j = int(bad[0])
        rng = f"[0, {n_db})" if n_db is not None else "[0, n_db)"
        raise MetricInputError(f"candidates[{j}] = {int(c[j])} is neither -1 (none) nor a database index in {rng}")
    both = np.flatnonzero((c >= 0) & (answers >= 0))
    if both.size:
        j = int(both[0])
        raise MetricInputError(f"candidates[{j}] = {int(c[j])} but answers[{j}] = {int(answers[j])}: a candidate is "
                               "the guess of an abstention; an answered query has candidate -1")
    return np.where(answers >= 0, answers, c)


def _confidences(confidences: Any, n: int) -> np.ndarray:
    try:
        c = np.asarray(confidences, dtype=np.float64).ravel()
    except (TypeError, ValueError) as exc:
        raise MetricInputError(f"confidences must be numbers: {exc}") from None
    if c.size != n:
        raise MetricInputError(f"confidences has {c.size} entries but answers has {n}; expected one per query")
    bad = np.flatnonzero(np.isnan(c) | (c == -np.inf))
    if bad.size:
        j = int(bad[0])
        raise MetricInputError(f"confidences[{j}] = {c[j]!r}; expected a finite number or +inf (higher = surer)")
    return c


@dataclass(frozen=True)
class _Ragged:
    """One integer array per query, stored flat (CSR): row ``i`` is ``values[offsets[i]:offsets[i + 1]]``."""

    offsets: np.ndarray
    values: np.ndarray

    @property
    def lengths(self) -> np.ndarray:
        return np.diff(self.offsets)

    @property
    def rows(self) -> np.ndarray:
        """The row (query) index of every flat value."""
        return np.repeat(np.arange(self.lengths.size, dtype=np.int64), self.lengths)

    @property
    def positions(self) -> np.ndarray:
        """The position of every flat value inside its row (0 = first)."""
        return np.arange(self.values.size, dtype=np.int64) - np.repeat(self.offsets[:-1], self.lengths)

    def __len__(self) -> int:
        return int(self.lengths.size)

    def row(self, i: int) -> np.ndarray:
        return self.values[self.offsets[i]:self.offsets[i + 1]]


def _ragged(items: Sequence[Any], what: str, n_db: int | None) -> _Ragged:
    """Validate and flatten a sequence of index arrays (``None`` = empty) into a :class:`_Ragged`."""
    arrays = [np.asarray(() if p is None else p) for p in items]
    for i, arr in enumerate(arrays):
        if arr.ndim != 1:
            if arr.ndim == 0:
                raise MetricInputError(f"{what}[{i}] = {arr!r}; expected a sequence of integer indices")
            raise MetricInputError(f"{what}[{i}] must be 1-D, got shape {arr.shape}")
    lengths = np.fromiter((a.size for a in arrays), dtype=np.int64, count=len(arrays))
    offsets = np.zeros(len(arrays) + 1, dtype=np.int64)
    np.cumsum(lengths, out=offsets[1:])
    nonempty = [a for a in arrays if a.size]
    if not nonempty:
        return _Ragged(offsets, np.zeros(0, dtype=np.int64))
    kinds = {a.dtype.kind for a in nonempty}
    if not kinds <= {"i", "u", "f"}:
        i = next(i for i, a in enumerate(arrays) if a.size and a.dtype.kind not in "iuf")
        raise MetricInputError(f"{what}[{i}] must hold integer indices, got {arrays[i][:5].tolist()!r} "
                               f"(dtype {arrays[i].dtype})")
    flat = np.concatenate(nonempty)
    row_of = lambda j: int(np.searchsorted(offsets, j, side="right") - 1)  # noqa: E731
    if flat.dtype.kind == "f":
        bad = np.flatnonzero(~np.isfinite(flat) | (flat != np.round(flat)))
        if bad.size:
            raise MetricInputError(f"{what}[{row_of(bad[0])}] contains {flat[bad[0]]!r}, not an integer index")
    flat = flat.astype(np.int64)
    bad = np.flatnonzero((flat < 0) | ((flat >= n_db) if n_db is not None else False))
    if bad.size:
        rng = f"[0, {n_db})" if n_db is not None else "[0, n_db)"
        raise MetricInputError(f"{what}[{row_of(bad[0])}] contains {int(flat[bad[0]])}, outside the database "
                               f"index range {rng}")
    return _Ragged(offsets, flat)


def _positives(positives: Sequence[Any], n: int, n_db: int | None) -> _Ragged:
    if isinstance(positives, np.ndarray) and positives.ndim == 2 and positives.dtype == bool:
        raise MetricInputError("positives must be a sequence of index arrays, one per query, not a boolean matrix "
                               "(use GroundTruth.from_matrix(...).all_positives())")
    if len(positives) != n:
        raise MetricInputError(f"positives has {len(positives)} entries but there are {n} queries; "
                               "expected one (possibly empty) index array per query")
    return _ragged(positives, "positives", n_db)


def _rankings(rankings: Sequence[Any], n: int, n_db: int | None) -> _Ragged:
    if len(rankings) != n:
        raise MetricInputError(f"rankings has {len(rankings)} entries but positives has {n}; expected one per query")
    return _ragged(rankings, "rankings", n_db)


def _membership(pos: _Ragged, rows: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Boolean per (row, value) pair: ``values[k]`` is among the positives of query ``rows[k]``."""
    if values.size == 0 or pos.values.size == 0:
        return np.zeros(values.size, dtype=bool)
    base = int(max(pos.values.max(), values.max())) + 1  # (row, value) -> one int64 key
    keys = np.sort(pos.rows * base + pos.values)
    wanted = rows * base + values
    at = np.minimum(np.searchsorted(keys, wanted), keys.size - 1)
    return keys[at] == wanted


def _ks(ks: Iterable[int], what: str) -> tuple[int, ...]:
    out = tuple(ks)
    if not out or any(not isinstance(k, (int, np.integer)) or isinstance(k, bool) or k < 1 for k in out):
        raise MetricInputError(f"{what} must be positive integers, got {out!r}")
    return tuple(sorted({int(k) for k in out}))


def _correct(answers: np.ndarray, positives: _Ragged) -> np.ndarray:
    """Boolean per query: answered and the answer is one of its positives."""
    out = np.zeros(answers.size, dtype=bool)
    idx = np.flatnonzero(answers >= 0)
    out[idx] = _membership(positives, idx, answers[idx])
    return out


# --- outcomes and the single operating point ------------------------------------------------------------
def outcomes(*, answers: Any, positives: Sequence[Any], n_db: int | None = None) -> np.ndarray:
    """Per-query outcome labels ``"TP" | "FP" | "FN" | "TN"`` (the paper's Table 10).

    - ``TP``: answered (``answers[i] >= 0``) and ``answers[i] in positives[i]``;
    - ``FP``: answered and ``answers[i] not in positives[i]`` (including ``positives[i]`` empty);
    - ``FN``: abstained (``answers[i] == -1``) and ``positives[i]`` non-empty;
    - ``TN``: abstained and ``positives[i]`` empty.

    Returns an object array of strings, one per query.
    """
    n_db = _check_n_db(n_db)
    a = _answers(answers, n_db)
    pos = _positives(positives, a.size, n_db)
    has_pos = pos.lengths > 0
    correct = _correct(a, pos)
    answered = a >= 0
    out = np.where(answered, np.where(correct, "TP", "FP"), np.where(has_pos, "FN", "TN")).astype(object)
    return out


def _counts(answered: np.ndarray, correct: np.ndarray, has_pos: np.ndarray) -> dict[str, int]:
    tp = int(np.sum(answered & correct))
    fp = int(np.sum(answered & ~correct))
    fn = int(np.sum(~answered & has_pos))
    tn = int(np.sum(~answered & ~has_pos))
    return {"tp": tp, "fp": fp, "fn": fn, "tn": tn}


# --- the PR curve ---------------------------------------------------------------------------------------
@dataclass(frozen=True)
class PRCurve:
    """A precision-recall curve from thresholding the confidence (see :func:`pr_curve`).

    All arrays have one entry per point; point 0 is the anchor (nothing predicted) with ``threshold`` NaN,
    precision 1 and both recalls 0. Point ``k >= 1`` predicts the queries with a guess (answered, or
    abstained naming a candidate) whose ``confidence >= threshold[k]``; thresholds strictly decrease (``+inf``
    may be the first).
    """

    thresholds: np.ndarray
    precision: np.ndarray
    recall: np.ndarray
    recall_paper: np.ndarray
    tp: np.ndarray
    fp: np.ndarray
    fn: np.ndarray
    tn: np.ndarray

    @property
    def f1(self) -> np.ndarray:
        """Standard F1 per point: ``2 P R / (P + R)`` (0 where ``P + R = 0``)."""
        return _f1_array(self.precision, self.recall)

    @property
    def f1_paper(self) -> np.ndarray:
        """Paper F1 per point: ``2 P R_paper / (P + R_paper)``."""
        return _f1_array(self.precision, self.recall_paper)

    def to_frame(self) -> Any:
        """The curve as a pandas DataFrame (one row per point)."""
        import pandas as pd

        return pd.DataFrame({"threshold": self.thresholds, "precision": self.precision, "recall": self.recall,
                             "recall_paper": self.recall_paper, "f1": self.f1, "f1_paper": self.f1_paper,
                             "tp": self.tp, "fp": self.fp, "fn": self.fn, "tn": self.tn})

    def __len__(self) -> int:
        return int(self.thresholds.size)


def _f1_array(p: np.ndarray, r: np.ndarray) -> np.ndarray:
    s = p + r
    return np.divide(2.0 * p * r, s, out=np.zeros_like(s, dtype=np.float64), where=s > 0)


def _safe_div(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    num = num.astype(np.float64)
    return np.divide(num, den, out=np.zeros_like(num), where=den > 0)


def _curve(answers: np.ndarray, conf: np.ndarray, pos: _Ragged) -> PRCurve:
    has_pos = pos.lengths > 0
    correct = _correct(answers, pos)
    answered = answers >= 0
    n_pos = int(has_pos.sum())
    n_no_pos = int((~has_pos).sum())
    idx = np.flatnonzero(answered)
    c = conf[idx]
    order = np.argsort(-c, kind="stable")
    c_sorted = c[order]
    is_tp = correct[idx][order]
    wrong_pos = (~correct[idx] & has_pos[idx])[order]
    wrong_nopos = (~has_pos[idx])[order]
    # group ends: the last position of each distinct confidence (ties move together)
    if c_sorted.size:
        ends = np.flatnonzero(np.r_[c_sorted[1:] != c_sorted[:-1], True])
        thresholds = c_sorted[ends]
        tp = np.cumsum(is_tp)[ends]
        fp_pos = np.cumsum(wrong_pos)[ends]
        fp_nopos = np.cumsum(wrong_nopos)[ends]
    else:
        thresholds = tp = fp_pos = fp_nopos = np.zeros(0, dtype=np.int64)
    thresholds = np.r_[np.nan, thresholds.astype(np.float64)]
    tp = np.r_[0, tp].astype(np.int64)
    fp_pos = np.r_[0, fp_pos].astype(np.int64)
    fp_nopos = np.r_[0, fp_nopos].astype(np.int64)
    fp = fp_pos + fp_nopos
    fn = n_pos - tp - fp_pos  # queries with a positive that are not predicted at this threshold
    tn = n_no_pos - fp_nopos
    precision = _safe_div(tp, tp + fp)
    precision[0] = 1.0  # the anchor
    recall = _safe_div(tp, np.full(tp.shape, n_pos))
    recall_paper = _safe_div(tp, tp + fn)
    return PRCurve(thresholds, precision, recall, recall_paper, tp, fp, fn, tn)


def pr_curve(*, answers: Any, confidences: Any, positives: Sequence[Any], n_db: int | None = None,
             candidates: Any = None) -> PRCurve:
    """The precision-recall curve by thresholding the confidence over every query's guess.

    The guess of query ``i`` is ``answers[i]`` when it answered, else ``candidates[i]`` (``-1`` or
    ``candidates=None``: no guess; see the module docstring). For every distinct confidence ``t`` among the
    queries with a guess (in decreasing order), the guesses with ``confidence >= t`` are predictions and all
    others abstain (queries tied at ``t`` move together). An abstention without a candidate never becomes a
    prediction, so the curve of a localizer that abstains below its own threshold ``mu`` without naming its
    candidate ends at ``mu``. At each ``t``, with the outcomes of the
    module docstring: ``P(t) = TP / (TP + FP)``, ``R(t) = TP / Q+`` (``Q+`` = queries with at least one
    positive) and ``R_paper(t) = TP / (TP + FN)``, a rate over an empty set reported as 0 (sklearn's
    ``zero_division=0``; e.g. ``R(t) = 0`` when no query has a positive). The curve starts at the anchor
    (``R = R_paper = 0``, ``P = 1``; threshold NaN). Both recalls are non-decreasing along the curve.

    ``+inf`` confidences form the first (surest) threshold; ``NaN`` / ``-inf`` raise
    :class:`MetricInputError`. With all confidences equal the curve is the anchor plus one point; with no
    answered query it is the anchor alone.
    """
    n_db = _check_n_db(n_db)
    a = _answers(answers, n_db)
    g = _guesses(a, candidates, n_db)
    conf = _confidences(confidences, a.size)
    pos = _positives(positives, a.size, n_db)
    return _curve(g, conf, pos)


def _trapezoid(x: np.ndarray, y: np.ndarray) -> float:
    return float(np.sum(np.diff(x) * (y[1:] + y[:-1]) / 2.0)) if x.size > 1 else 0.0


def curve_summary(curve: PRCurve) -> dict[str, float]:
    """Threshold-free numbers from a :class:`PRCurve` (see :func:`localization_summary` for formulas)."""
    p, r, rp = curve.precision, curve.recall, curve.recall_paper
    perfect = curve.fp == 0  # precision exactly 1 (the anchor included), decided on integer counts
    r_p100 = float(r[perfect].max())
    has_point = len(curve) > 1
    p_r0 = float(p[1]) if has_point else 0.0
    return {
        "max_f1": float(curve.f1.max()),
        "max_f1_paper": float(curve.f1_paper.max()),
        "auprc": _trapezoid(r, p),
        "auprc_paper": _trapezoid(rp, p),
        "recall_at_100p": r_p100,
        "recall_paper_at_100p": float(rp[perfect].max()),
        "precision_at_top": p_r0,
        "extended_precision": (p_r0 + (r_p100 if p_r0 >= 1.0 else 0.0)) / 2.0,
    }


# --- the single operating point -----------------------------------------------------------------------
def _point(answered: np.ndarray, correct: np.ndarray, has_pos: np.ndarray) -> dict[str, float | int]:
    """Precision, both recalls, both F1s and the counts of one set of predictions (``0 / 0 := 0``)."""
    counts = _counts(answered, correct, has_pos)
    tp, fp, fn = counts["tp"], counts["fp"], counts["fn"]
    n_pos = int(has_pos.sum())
    precision = _ratio(tp, tp + fp)
    recall = _ratio(tp, n_pos)
    recall_paper = _ratio(tp, tp + fn)
    out: dict[str, float | int] = {
        "precision": precision,
        "recall": recall,
        "recall_paper": recall_paper,
        "f1": _f1(precision, recall),
        "f1_paper": _f1(precision, recall_paper),
    }
    out.update(counts)
    out.update({"n_queries": int(answered.size), "n_with_positive": n_pos, "n_answered": tp + fp})
    return out


def operating_point(*, answers: Any, confidences: Any, positives: Sequence[Any], threshold: float,
                    n_db: int | None = None, candidates: Any = None) -> dict[str, float | int]:
    """The operating point "answer only when ``confidence > threshold``" of one run's guesses.

    With ``g[i]`` the guess (``answers[i]``, else ``candidates[i]``; see the module docstring), query ``i``
    is predicted as ``g[i]`` when ``g[i] >= 0`` and ``confidences[i] > threshold`` (strictly: the paper's rule
    "output j* if rho > mu"), and abstains otherwise. Then, exactly as in
    :func:`localization_summary`: ``precision = TP / (TP + FP)``, ``recall = TP / Q+``,
    ``recall_paper = TP / (TP + FN)``, ``f1`` and ``f1_paper`` the harmonic means, rates over empty sets
    reported as 0 (sklearn's ``zero_division=0``), plus the counts ``tp, fp, fn, tn, n_queries,
    n_with_positive, n_answered`` and ``threshold``.

    For a localizer whose guess and confidence do not depend on its own threshold (the cone matcher's best
    match and uniqueness ratio), this equals the summary of a run with ``mu = threshold``, whichever ``mu``
    the run itself used as long as its abstentions name their candidates (or it used ``mu = 0``).
    """
    n_db = _check_n_db(n_db)
    a = _guesses(_answers(answers, n_db), candidates, n_db)
    conf = _confidences(confidences, a.size)
    pos = _positives(positives, a.size, n_db)
    try:
        t = float(threshold)
    except (TypeError, ValueError):
        raise MetricInputError(f"threshold must be a number, got {threshold!r}") from None
    if math.isnan(t):
        raise MetricInputError("threshold must be a number, got nan")
    answered = (a >= 0) & (conf > t)
    kept = np.where(answered, a, ABSTAIN)
    out = _point(answered, _correct(kept, pos), pos.lengths > 0)
    out["threshold"] = t
    return out


# --- the summary ----------------------------------------------------------------------------------------
def localization_summary(*, answers: Any, confidences: Any, positives: Sequence[Any],
                         n_db: int | None = None, candidates: Any = None) -> dict[str, float | int]:
    """Every localization metric of one run, at its operating point and over the confidence sweep.

    The operating point is the localizer's own decisions (``answers``); the sweep covers every query's guess
    (``answers``, else ``candidates``; see the module docstring).

    With TP/FP/FN/TN from :func:`outcomes`, ``Q`` queries and ``Q+`` of them with at least one positive
    (a rate over an empty set, ``0 / 0``, is reported as ``0``: sklearn's ``zero_division=0``; e.g.
    ``precision = 0`` when nothing is answered, ``recall = 0`` when no query has a positive):

    - ``precision = TP / (TP + FP)``;
    - ``recall = TP / Q+`` (VPR literature: a wrong answer is a miss too);
    - ``recall_paper = TP / (TP + FN)`` (the paper's Eq. 6: only abstentions are misses);
    - ``f1 = 2 precision recall / (precision + recall)``; ``f1_paper`` the same with ``recall_paper``;
    - ``operating_precision = precision``, ``operating_recall = recall``, ``operating_recall_paper =
      recall_paper``, ``operating_f1 = f1``: the same numbers, named as the operating point beside the curve;
    - from :func:`pr_curve` over the guesses (points ``k = 0..m``, point 0 the anchor):
      ``max_f1 = max_k F1_k`` (standard recall), ``max_f1_paper`` (paper recall);
      ``auprc = sum_k (R_k+1 - R_k) (P_k+1 + P_k) / 2`` (trapezoids over standard recall, anchor included;
      ``<= 1``), ``auprc_paper`` the same over ``R_paper``;
      ``recall_at_100p = max {R_k : FP_k = 0}`` (0 if only the anchor has precision 1),
      ``recall_paper_at_100p`` likewise;
      ``precision_at_top = P_1`` (precision of the most confident answers: VPR-Bench's ``P_R0``; 0 when
      nothing is answered);
      ``extended_precision = (P_R0 + R_P100) / 2`` with ``R_P100 = recall_at_100p`` if ``P_R0 = 1`` else 0
      (VPR-Bench's EP);
    - counts ``tp, fp, fn, tn``, ``n_queries = Q``, ``n_with_positive = Q+``, ``n_answered = TP + FP``,
      ``n_candidates`` (abstentions that name a candidate) and ``n_no_guess`` (abstentions that name none:
      the curve is whole exactly when this is 0).

    Args:
        answers: int per query, ``-1`` = abstain.
        candidates: int per query, an abstention's best guess (``-1`` = none, and ``-1`` wherever answered);
            ``None``: no query names one.
        confidences: float per query, higher = surer; finite or ``+inf``.
        positives: one array of positive database indices per query (may be empty).
        n_db: the database size; when given, answers and positives must lie in ``[0, n_db)``.
    """
    n_db = _check_n_db(n_db)
    a = _answers(answers, n_db)
    g = _guesses(a, candidates, n_db)
    conf = _confidences(confidences, a.size)
    pos = _positives(positives, a.size, n_db)
    point = _point(a >= 0, _correct(a, pos), pos.lengths > 0)
    out = {k: point[k] for k in ("precision", "recall", "recall_paper", "f1", "f1_paper")}
    out.update({f"operating_{k}": point[k] for k in OPERATING_NAMES})
    out.update(curve_summary(_curve(g, conf, pos)))
    out.update({k: v for k, v in point.items() if k not in out})
    abstained = a < 0
    out["n_candidates"] = int(np.sum(abstained & (g >= 0)))
    out["n_no_guess"] = int(np.sum(abstained & (g < 0)))
    return out


# --- Recall@K -------------------------------------------------------------------------------------------
def recall_at_k_with_reasons(*, rankings: Sequence[Any], positives: Sequence[Any],
                             ks: Iterable[int] = DEFAULT_RECALL_KS,
                             n_db: int | None = None) -> tuple[dict[str, float], dict[str, str]]:
    """:func:`recall_at_k`'s values and, for each one that is undefined (NaN), why: ``(values, reasons)``.

    ``reasons`` maps a metric name (``recall_at_{K}_with_positive`` / ``recall_at_{K}_all_queries``) to one
    line naming how many queries have a ranking too short to decide their hit at ``K``.
    """
    n_db = _check_n_db(n_db)
    ks = _ks(ks, "ks")
    pos = _positives(positives, len(positives), n_db)
    ranks = _rankings(rankings, len(pos), n_db)
    has_pos = pos.lengths > 0
    n_pos = int(np.sum(has_pos))
    # rank of the first positive per query (inf if none): a hit at K iff first < K
    hit = _membership(pos, ranks.rows, ranks.values)
    first = np.full(len(pos), np.inf)
    np.minimum.at(first, ranks.rows[hit], ranks.positions[hit].astype(np.float64))
    lengths = ranks.lengths
    values: dict[str, float] = {}
    reasons: dict[str, str] = {}
    for k in ks:
        depth = k if n_db is None else min(k, n_db)
        # the hit at K is known when the query has no positive (never a hit), a positive is in its ranking
        # (hit at K iff it is in the first K rows), or the ranking has at least min(K, n_db) rows
        unknown = has_pos & ~np.isfinite(first) & (lengths < depth)
        names = (f"recall_at_{k}_with_positive", f"recall_at_{k}_all_queries")
        if unknown.any():
            n_unknown = int(unknown.sum())
            why = (f"{n_unknown} of {len(pos)} queries rank fewer than min(K, n_db) = {depth} database rows "
                   f"(shortest: {int(lengths[unknown].min())}) and have no positive among them, so whether a "
                   f"positive is in their top {k} is unknown; rank at least {depth} rows (ranking_k)")
            for name in names:
                values[name] = math.nan
                reasons[name] = why
            continue
        hits = int(np.sum(first < k))
        values[names[0]] = _ratio(hits, n_pos)
        values[names[1]] = _ratio(hits, len(pos))
    return values, reasons


def recall_at_k(*, rankings: Sequence[Any], positives: Sequence[Any], ks: Iterable[int] = DEFAULT_RECALL_KS,
                n_db: int | None = None) -> dict[str, float]:
    """Recall@K from ranked candidates, with both denominators under separate names.

    A query is a hit at K when any of ``rankings[i][:K]`` is in ``positives[i]``. With ``H_K`` hits, ``Q``
    queries and ``Q+`` of them with at least one positive:

    - ``recall_at_{K}_with_positive = H_K / Q+`` (NetVLAD's "Recall@N", the VPR standard);
    - ``recall_at_{K}_all_queries = H_K / Q``;
    - a rate over an empty set is ``0.0`` (sklearn's ``zero_division=0``): ``Q+ = 0`` gives
      ``recall_at_{K}_with_positive = 0``, no query at all gives 0 for both.

    **Undefined (NaN).** A ranking shorter than ``min(K, n_db)`` rows (``K`` when ``n_db`` is not given;
    ``None`` or empty = zero rows) that holds none of the query's positives cannot say whether a positive
    would have been in the top K. If any query with a positive is in that case, both numbers at that K are
    ``NaN``, never the shallower recall copied (a top-5 ranking does not give R@10);
    :func:`recall_at_k_with_reasons` says why. A query without a positive is always a miss, whatever its
    ranking. Where defined, both are non-decreasing in K, and once undefined they stay undefined for
    larger K.
    """
    return recall_at_k_with_reasons(rankings=rankings, positives=positives, ks=ks, n_db=n_db)[0]


# --- scene recognition ----------------------------------------------------------------------------------
def _label_kind(values: Iterable[Any]) -> set[str]:
    kinds = set()
    for v in values:
        if isinstance(v, str):
            kinds.add("name")
        elif isinstance(v, (int, np.integer)) and not isinstance(v, bool):
            kinds.add("index")
        else:
            raise MetricInputError(f"scene guesses and labels must be class indices or class names, got {v!r}")
    return kinds


def scene_precision_at_k(*, guesses: Sequence[Sequence[Any] | None], labels: Sequence[Iterable[Any] | None],
                         ks: Iterable[int] = DEFAULT_SCENE_KS) -> dict[str, float | int]:
    """Top-K scene precision with multi-label ground truth.

    Image ``i`` is a hit at K when any of ``guesses[i][:K]`` is in ``labels[i]``. Images whose label set is
    empty or ``None`` are unlabelled and excluded from both counts. With ``H_K`` hits over ``L`` labelled
    images: ``scene_precision_at_{K} = H_K / L``, reported as 0 when ``L = 0`` (a rate over an empty set,
    sklearn's ``zero_division=0``); ``scene_n_labelled = L`` tells that case apart.

    Guesses and labels are both class indices or both class names; mixing the two raises
    :class:`MetricInputError` (they could never match).
    """
    ks = _ks(ks, "ks")
    if len(guesses) != len(labels):
        raise MetricInputError(f"guesses has {len(guesses)} entries but labels has {len(labels)}; "
                               "expected one per image")
    guess_lists = [list(g) if g is not None else [] for g in guesses]
    label_sets = [set(lab) if lab is not None else set() for lab in labels]
    gk = _label_kind(v for g in guess_lists for v in g)
    lk = _label_kind(v for s in label_sets for v in s)
    if gk and lk and not (gk & lk):
        raise MetricInputError(f"scene guesses are class {'/'.join(sorted(gk))}s but labels are class "
                               f"{'/'.join(sorted(lk))}s; convert one to the other")
    first = []
    for g, s in zip(guess_lists, label_sets):
        if not s:
            continue
        first.append(next((j for j, v in enumerate(g) if v in s), np.inf))
    first_arr = np.asarray(first, dtype=np.float64)
    out: dict[str, float | int] = {}
    for k in ks:
        out[f"scene_precision_at_{k}"] = _ratio(int(np.sum(first_arr < k)), first_arr.size)
    out["scene_n_labelled"] = int(first_arr.size)
    return out


# --- the registry of metric names -----------------------------------------------------------------------
@dataclass(frozen=True)
class Metric:
    """A registered metric name: what it means, which function computes it and what it needs."""

    name: str
    description: str
    function: Callable[..., Mapping[str, Any]]
    needs: str  # "answers", "rankings" or "scenes"
    higher_is_better: bool = True


def _register() -> dict[str, Metric]:
    loc = [
        ("precision", "TP / (TP + FP)"),
        ("recall", "TP / #queries with a positive (VPR standard)"),
        ("recall_paper", "TP / (TP + FN) (the paper's recall; can exceed precision)"),
        ("f1", "2 P R / (P + R) with the standard recall"),
        ("f1_paper", "2 P R / (P + R) with the paper recall"),
        ("operating_precision", "precision of the localizer's own decisions (= precision)"),
        ("operating_recall", "standard recall of the localizer's own decisions (= recall)"),
        ("operating_recall_paper", "paper recall of the localizer's own decisions (= recall_paper)"),
        ("operating_f1", "F1 of the localizer's own decisions (= f1)"),
        ("max_f1", "max F1 (standard recall) over the confidence sweep"),
        ("max_f1_paper", "max F1 (paper recall) over the confidence sweep"),
        ("auprc", "trapezoidal area under precision vs standard recall, from (0, 1)"),
        ("auprc_paper", "trapezoidal area under precision vs paper recall, from (0, 1)"),
        ("recall_at_100p", "largest standard recall at precision 1"),
        ("recall_paper_at_100p", "largest paper recall at precision 1"),
        ("precision_at_top", "precision of the most confident answers (VPR-Bench P_R0)"),
        ("extended_precision", "(P_R0 + R_P100) / 2, R_P100 = 0 unless P_R0 = 1 (VPR-Bench EP)"),
    ]
    counts = [("tp", "true positives"), ("fp", "false positives"), ("fn", "false negatives"),
              ("tn", "true negatives"), ("n_queries", "queries scored"),
              ("n_with_positive", "queries with at least one positive"), ("n_answered", "queries answered"),
              ("n_candidates", "abstentions naming a candidate (swept by the curve)"),
              ("n_no_guess", "abstentions naming no candidate (0: the curve is whole)")]
    reg: dict[str, Metric] = {}
    for name, desc in loc:
        reg[name] = Metric(name, desc, localization_summary, "answers")
    for name, desc in counts:
        reg[name] = Metric(name, desc, localization_summary, "answers", higher_is_better=name in ("tp", "tn"))
    for k in DEFAULT_RECALL_KS:
        reg[f"recall_at_{k}_with_positive"] = Metric(
            f"recall_at_{k}_with_positive", f"hits in top {k} / #queries with a positive", recall_at_k, "rankings")
        reg[f"recall_at_{k}_all_queries"] = Metric(
            f"recall_at_{k}_all_queries", f"hits in top {k} / #queries", recall_at_k, "rankings")
    for k in DEFAULT_SCENE_KS:
        reg[f"scene_precision_at_{k}"] = Metric(
            f"scene_precision_at_{k}", f"images with a label among the top {k} scene guesses / labelled images",
            scene_precision_at_k, "scenes")
    reg["scene_n_labelled"] = Metric("scene_n_labelled", "images with scene labels", scene_precision_at_k,
                                     "scenes")
    return reg


#: metric name -> :class:`Metric` (data, not code paths: the leaderboard and reports look names up here).
METRICS: dict[str, Metric] = _register()


def get_metric(name: str) -> Metric:
    """The registered :class:`Metric` called ``name``; :class:`UnknownNameError` lists the known names."""
    try:
        return METRICS[name]
    except KeyError:
        raise UnknownNameError("metric", name, list(METRICS)) from None


def check_metric_names(names: Iterable[str]) -> list[str]:
    """Validate metric names (raises :class:`UnknownNameError` on the first unknown one)."""
    names = list(names)
    for name in names:
        get_metric(name)
    return names


__all__ = [
    "ABSTAIN", "DEFAULT_RECALL_KS", "DEFAULT_SCENE_KS", "METRICS", "OPERATING_NAMES", "OUTCOMES", "Metric", "PRCurve",
    "check_metric_names", "curve_summary", "get_metric", "localization_summary", "operating_point", "outcomes",
    "pr_curve", "recall_at_k", "recall_at_k_with_reasons", "scene_precision_at_k",
]
