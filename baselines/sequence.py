"""Online cone sequence matching and windowed uniqueness (docs/algorithms.md sections 6 and 7), numpy only.

Descriptor-agnostic: the input is a similarity (higher = more alike, non-negative, 0 = "not retrieved")
between each query frame and each database frame, either as a dense ``[n_queries, n_db]`` array
(:func:`cone_match`) or one sparse row per frame (:class:`ConeMatcher`, e.g. the top-K retrieval hits).

**Hits.** Of each query row ``k`` the cone counts only its ``cone_hits`` strongest entries, ``H(k)`` (the
row's largest similarities, ties to the lower database index; ``cone_hits=None`` keeps every nonzero).
The default is 1, as the authors' OMPR code counts one top-1 hit per query: summing all K = 5 retrieval
hits lets the wrong places' hits outvote the true track, and the backward cone of a later ``j`` covers more
of a hit cluster, which pulls ``best`` ahead of the true place (``benchmarks/cone_hits_study.py`` shows
both). ``cone_hits = 5`` on top-5 rows is the earlier behaviour exactly.

**Cone score** (Eq. 5 of the paper). When query ``i`` arrives, for every database index ``j``::

    s[i, j] = (1 / n_q) * sum_{k = max(0, i - n_q + 1)}^{i}  sum_{x in I(i - k, j) & H(k)}  S[k, x]
    I(0, j) = {j}
    I(d, j) = {x : max(0, T(j - d * v_max)) <= x <= T(j - d * v_min)}   for d >= 1   (empty if hi < lo)

with ``T`` truncation toward zero (the C++ ``int`` cast of the reference code; it makes ``hi = 0`` when
``j - d * v_min`` lies in ``(-1, 0)``, a quirk kept on purpose). Only rows ``<= i`` are used (online), the
first rows use what exists (no warm-up), and the divisor is always ``n_q``.

**Best match**: ``best[i] = argmax_j s[i, j]``, the first index on ties.

**Uniqueness ratio** (similarities, higher is better)::

    s2 = max{ s[i, j] : j outside [best - h, best + h] }   with h = window // 2, clipped to [0, n_db - 1];
    s2 = 0 when that complement is empty
    ratio = s[i, best] / s2,   +inf when s2 == 0 < s[i, best],   0.0 when s[i, best] == 0

The decision is ``best[i]`` when ``ratio[i] > mu`` (``mu = 1.2`` in the paper), otherwise abstain. Because
``s[i, best]`` is the row maximum, a ratio is always ``0.0`` (nothing scored: abstain for every ``mu >= 0``)
or ``>= 1`` (possibly ``inf``); :func:`decide` applies the rule.

**How it is computed.** Each nonzero ``(k, x, v)`` adds ``v`` to every ``j`` whose interval contains ``x``;
the intervals' bounds are non-decreasing in ``j``, so that set of ``j`` is one contiguous range
``[ja, jb]`` (tabulated once per ``(d, x)`` from the very same truncated bounds). A step therefore turns
the ``E <= n_q * K`` window entries into ``2E`` range events and evaluates the piecewise-constant score by
sorting them: ``O(E log E)`` per step, independent of the database size apart from the ``O(n_q * n_db)``
table built once. Exactly-zero regions are tracked with an integer coverage count, so "nothing scores
outside the window" gives exactly ``inf`` (no floating-point residue), and database indices that share the
same contributing entries share bit-identical scores (so structural ties go to the first index exactly).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass
from itertools import pairwise
from typing import NamedTuple

import numpy as np

from placebench.checks import check_int, check_number
from placebench.errors import MatcherInputError

__all__ = ["ConeMatcher", "ConeResult", "cone_match", "decide", "uniqueness_ratio"]

#: A window of at most this many entries is evaluated in plain Python (:meth:`ConeMatcher._evaluate_small`),
#: and a row of at most this many is checked in plain Python (:meth:`ConeMatcher._row_small`).
_SMALL_WINDOW = 32
_SMALL_ROW = 32

_EMPTY_INT = np.zeros(0, dtype=np.int64)
_EMPTY_FLOAT = np.zeros(0, dtype=np.float64)


class ConeResult(NamedTuple):
    """One step's outcome: ``best`` database index (first argmax) and its uniqueness ``ratio``."""

    best: int
    ratio: float


@dataclass(frozen=True)
class _Params:
    n_db: int
    n_q: int
    v_min: float
    v_max: float
    window: int
    cone_hits: int | None


def _check_params(n_db: int, n_q: int, v_min: float, v_max: float, window: int,
                  cone_hits: int | None) -> _Params:
    """The matcher's parameters checked (:mod:`placebench.checks`): integers exactly (``2.5``, ``True`` and
    ``"3"`` are refused, never truncated), speeds finite numbers with ``0 <= v_min <= v_max``, ``cone_hits``
    an integer ``>= 1`` or ``None`` (every hit)."""
    who, err = "cone matching", MatcherInputError
    n_db = check_int(n_db, "n_db", minimum=1, who=who, error=err)
    n_q = check_int(n_q, "n_q", minimum=1, who=who, error=err)
    window = check_int(window, "window", minimum=0, who=who, error=err)
    v_min = check_number(v_min, "v_min", minimum=0, who=who, error=err)
    v_max = check_number(v_max, "v_max", minimum=0, who=who, error=err)
    if cone_hits is not None:
        cone_hits = check_int(cone_hits, "cone_hits", minimum=1, who=who, error=err)
    if v_min > v_max:
        raise MatcherInputError(f"cone matching: speeds must satisfy v_min <= v_max, got v_min={v_min}, v_max={v_max}")
    return _Params(n_db, n_q, v_min, v_max, window, cone_hits)


def _strongest(x: np.ndarray, v: np.ndarray, hits: int | None) -> tuple[np.ndarray, np.ndarray]:
    """The ``hits`` largest entries of one row whose indices ``x`` are sorted ascending (ties to the lower
    index), still sorted by index; the whole row when ``hits`` is ``None`` or the row is no longer."""
    if hits is None or x.size <= hits:
        return x, v
    if hits == 1:
        i = int(np.argmax(v))  # the first maximum: the lowest index among equal similarities
        return x[i:i + 1], v[i:i + 1]
    keep = np.sort(np.argsort(-v, kind="stable")[:hits])
    return x[keep], v[keep]


def _range_tables(p: _Params) -> tuple[np.ndarray, np.ndarray]:
    """``ja[d, x]``, ``jb[d, x]``: the database indices ``j`` whose interval ``I(d, j)`` contains ``x``.

    ``I(d, j) = [max(0, T(j - d v_max)), T(j - d v_min)]``; both bounds are non-decreasing in ``j``, so
    ``{j : lo(j) <= x <= hi(j)} = [first j with hi(j) >= x, last j with lo(j) <= x]`` (empty when
    ``ja > jb``). The bounds are evaluated with the same float64 expression as the specification.
    """
    js = np.arange(p.n_db, dtype=np.float64)
    xs = np.arange(p.n_db, dtype=np.int64)
    ja = np.empty((p.n_q, p.n_db), dtype=np.int64)
    jb = np.empty((p.n_q, p.n_db), dtype=np.int64)
    ja[0] = xs
    jb[0] = xs
    for d in range(1, p.n_q):
        hi = np.trunc(js - d * p.v_min).astype(np.int64)
        lo = np.maximum(0, np.trunc(js - d * p.v_max).astype(np.int64))
        ja[d] = np.searchsorted(hi, xs, side="left")
        jb[d] = np.searchsorted(lo, xs, side="right") - 1
    return ja, jb


class ConeMatcher:
    """Online cone sequence matcher over a database of ``n_db`` frames (docs/algorithms.md sections 6 and 7).

    Call :meth:`reset` at the start of an episode and :meth:`step` once per query frame with that frame's
    nonzero similarities (e.g. the retrieval top-K: database indices and ``1 / distance``). Of each row it
    keeps the ``cone_hits`` strongest entries (default 1, the authors' top-1 hit; ``None`` = all), and it
    keeps the last ``n_q`` rows only. ``step`` returns :class:`ConeResult` ``(best, ratio)``; see the module
    docstring for the formulas and :func:`decide` for the answer rule.
    """

    def __init__(self, n_db: int, *, n_q: int = 10, v_min: float = 0.4, v_max: float = 2.5,
                 window: int = 10, cone_hits: int | None = 1) -> None:
        self._p = _check_params(n_db, n_q, v_min, v_max, window, cone_hits)
        self._ja, self._jb = _range_tables(self._p)
        # each row as arrays (the numpy form) and as lists (the plain-Python form), and its entry count
        self._rows: deque[tuple[np.ndarray, np.ndarray, list[int], list[float]]] = deque(maxlen=self._p.n_q)
        self._entries: deque[int] = deque(maxlen=self._p.n_q)
        # the last step's score segments (starts, values): arrays from the numpy form, lists from the plain one
        # (made into arrays only by scores(), which an online step never calls)
        self._segments: tuple[np.ndarray | list[int], np.ndarray | list[float]] = (_EMPTY_INT, _EMPTY_FLOAT)
        self.steps = 0

    # --- parameters ---------------------------------------------------------------------------------
    @property
    def n_db(self) -> int:
        return self._p.n_db

    @property
    def n_q(self) -> int:
        return self._p.n_q

    @property
    def v_min(self) -> float:
        return self._p.v_min

    @property
    def v_max(self) -> float:
        return self._p.v_max

    @property
    def window(self) -> int:
        return self._p.window

    @property
    def cone_hits(self) -> int | None:
        return self._p.cone_hits

    def config(self) -> dict[str, float | int | None]:
        return {"n_q": self.n_q, "v_min": self.v_min, "v_max": self.v_max, "window": self.window,
                "cone_hits": self.cone_hits}

    def reset(self) -> None:
        """Forget all past rows (a new episode starts)."""
        self._rows.clear()
        self._entries.clear()
        self._segments = (np.zeros(0, np.int64), np.zeros(0))
        self.steps = 0

    # --- one frame ----------------------------------------------------------------------------------
    def step(self, indices: np.ndarray | list[int], similarities: np.ndarray | list[float]) -> ConeResult:
        """Add the current frame's sparse similarity row and return ``(best, ratio)`` for it.

        ``indices``: distinct database indices in ``[0, n_db)``; ``similarities``: their values, finite
        and ``>= 0`` (zeros are ignored). Any order; an empty row is allowed. Only the row's ``cone_hits``
        strongest entries enter the cone (all of them are checked).
        """
        x = np.asarray(indices)
        v = np.asarray(similarities, dtype=np.float64)
        if x.ndim != 1 or v.ndim != 1 or x.shape != v.shape:
            raise MatcherInputError(f"ConeMatcher.step: indices and similarities must be 1-D of equal length, "
                                    f"got shapes {x.shape} and {v.shape}")
        if x.size and x.dtype.kind not in "iu":
            raise MatcherInputError(f"ConeMatcher.step: indices must be integers, got dtype {x.dtype}")
        if x.size <= _SMALL_ROW:
            xl, vl = self._row_small(x.tolist(), v.tolist())
            x, v = np.array(xl, dtype=np.int64), np.array(vl, dtype=np.float64)
        else:
            x, v = self._row(x, v)
            xl, vl = x.tolist(), v.tolist()
        self._rows.append((x, v, xl, vl))
        self._entries.append(len(xl))
        self.steps += 1
        if sum(self._entries) <= _SMALL_WINDOW:
            result = self._evaluate_small()
            if result is not None:
                return result
        return self._evaluate()

    def _bad_row(self, x: np.ndarray, v: np.ndarray) -> MatcherInputError | None:
        """The error for a row sorted by index, or ``None`` when it is valid."""
        if x.size == 0:
            return None
        if x[0] < 0 or x[-1] >= self._p.n_db:
            return MatcherInputError(f"ConeMatcher.step: database index out of range [0, {self._p.n_db}): "
                                     f"min {int(x[0])}, max {int(x[-1])}")
        if not np.isfinite(v).all() or v.min() < 0:
            return MatcherInputError("ConeMatcher.step: similarities must be finite and >= 0, got "
                                     f"min {v.min()!r}, max {v.max()!r}")
        if x.size > 1 and (x[1:] == x[:-1]).any():
            return MatcherInputError("ConeMatcher.step: duplicate database indices in one row: "
                                     f"{np.unique(x[1:][x[1:] == x[:-1]])[:5].tolist()}")
        return None

    def _row(self, x: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One row checked, sorted by index, its zeros dropped and cut to its ``cone_hits`` strongest."""
        if x.size == 0:
            return _EMPTY_INT, _EMPTY_FLOAT
        order = x.argsort(kind="stable")
        x, v = x[order].astype(np.int64, copy=False), v[order]
        error = self._bad_row(x, v)
        if error is not None:
            raise error
        keep = v > 0
        if not keep.all():
            x, v = x[keep], v[keep]
        return _strongest(x, v, self._p.cone_hits)

    def _row_small(self, xl: list[int], vl: list[float]) -> tuple[list[int], list[float]]:
        """:meth:`_row` in plain Python for a short row (the retrieval top-K): the same checks and errors,
        the same entries kept."""
        order = sorted(range(len(xl)), key=xl.__getitem__)
        xs = [xl[i] for i in order]
        vs = [vl[i] for i in order]
        if xs and (xs[0] < 0 or xs[-1] >= self._p.n_db or not all(0.0 <= w < math.inf for w in vs)
                   or any(a == b for a, b in pairwise(xs))):
            raise self._bad_row(np.array(xs, dtype=np.int64), np.array(vs, dtype=np.float64))  # type: ignore[misc]
        if not all(vs):
            kept = [(a, w) for a, w in zip(xs, vs) if w > 0.0]
            xs, vs = [a for a, _ in kept], [w for _, w in kept]
        hits = self._p.cone_hits
        if hits is not None and len(xs) > hits:
            if hits == 1:
                i = vs.index(max(vs))  # the first maximum: the lowest index among equal similarities
                return xs[i:i + 1], vs[i:i + 1]
            keep = sorted(sorted(range(len(vs)), key=lambda i: -vs[i])[:hits])
            return [xs[i] for i in keep], [vs[i] for i in keep]
        return xs, vs

    def _evaluate_small(self) -> ConeResult | None:
        """:meth:`_evaluate` in plain Python for a window of few entries (one or two hits per row), where
        numpy's per-call cost dominates; the same events in the same order with the same float additions,
        so the result is bit for bit :meth:`_evaluate`'s (``tests/baselines/test_sequence.py`` checks it).

        ``np.add.reduceat`` sums a group of events as ``first + (second + third + ...)``, left to right
        while the group has at most 8 events; a larger group (many ranges starting at one index) returns
        ``None`` and the numpy form decides.
        """
        p = self._p
        ja_of, jb_of = self._ja.item, self._jb.item
        pos: list[int] = []
        ends: list[int] = []
        vals: list[float] = []
        age = len(self._rows)
        for _, _, xr, vr in self._rows:  # oldest first, each row in ascending index order, as np.concatenate
            age -= 1
            for x, v in zip(xr, vr):
                a, b = ja_of(age, x), jb_of(age, x)
                if a <= b:
                    pos.append(a)
                    ends.append(b + 1)
                    vals.append(v)
        m = len(vals)
        if m == 0:
            self._segments = (_EMPTY_INT, _EMPTY_FLOAT)
            return ConeResult(0, 0.0)
        pos += ends
        weight = vals + [-v for v in vals]
        order = sorted(range(2 * m), key=pos.__getitem__)  # stable, as argsort(kind="stable")
        seg_start: list[int] = []
        values: list[float] = []
        total = 0.0
        coverage = 0
        t, n_events = 0, 2 * m
        while t < n_events:
            e = order[t]
            at = pos[e]
            u = t + 1
            while u < n_events and pos[order[u]] == at:
                u += 1
            if u - t > 8:
                return None
            rest = 0.0
            for k in range(t + 1, u):
                rest += weight[order[k]]
                coverage += 1 if order[k] < m else -1
            coverage += 1 if e < m else -1
            group = weight[e] + rest if u - t > 1 else weight[e]
            total = group if t == 0 else total + group
            if at < p.n_db:
                seg_start.append(at)
                values.append(total if coverage else 0.0)
            t = u
        self._segments = (seg_start, values)
        s_best = max(values)
        best_seg = values.index(s_best)
        if s_best <= 0.0:
            return ConeResult(0, 0.0)
        best = seg_start[best_seg]
        lo, hi = best - p.window // 2, best + p.window // 2
        s2 = 0.0
        found = False
        last = len(seg_start) - 1
        for t, (start, value) in enumerate(zip(seg_start, values)):
            end = seg_start[t + 1] - 1 if t < last else p.n_db - 1
            if start < lo or end > hi:
                s2 = value if not found or value > s2 else s2
                found = True
        ratio = s_best / s2 if s2 > 0.0 else math.inf
        return ConeResult(best, ratio)

    def _evaluate(self) -> ConeResult:
        p = self._p
        n_rows = len(self._rows)
        xs = [r[0] for r in self._rows]  # oldest first; row r has age d = n_rows - 1 - r
        sizes = [a.size for a in xs]
        total = sum(sizes)
        if total == 0:
            self._segments = (np.zeros(0, np.int64), np.zeros(0))
            return ConeResult(0, 0.0)
        x = np.concatenate(xs)
        v = np.concatenate([r[1] for r in self._rows])
        d = np.repeat(np.arange(n_rows - 1, -1, -1), sizes)
        ja = self._ja[d, x]
        jb = self._jb[d, x]
        ok = ja <= jb
        if not ok.all():
            ja, jb, v = ja[ok], jb[ok], v[ok]
            if ja.size == 0:
                self._segments = (np.zeros(0, np.int64), np.zeros(0))
                return ConeResult(0, 0.0)
        m = ja.size
        pos = np.concatenate((ja, jb + 1))
        weight = np.concatenate((v, -v))
        order = pos.argsort(kind="stable")
        pos = pos[order]
        new = np.empty(pos.size, dtype=bool)
        new[0] = True
        np.not_equal(pos[1:], pos[:-1], out=new[1:])
        starts = new.nonzero()[0]
        seg_start = pos[starts]
        values = np.add.reduceat(weight[order], starts).cumsum()
        coverage = np.add.reduceat(np.where(order < m, 1, -1), starts).cumsum()
        values[coverage == 0] = 0.0
        inside = seg_start < p.n_db  # the last event may sit at n_db (a range ending at the border)
        if not inside.all():
            seg_start, values = seg_start[inside], values[inside]
        self._segments = (seg_start, values)
        best_seg = int(np.argmax(values))
        s_best = float(values[best_seg])
        best = int(seg_start[best_seg])
        if s_best <= 0.0:  # nothing scored (cannot happen with positive entries; kept for safety)
            return ConeResult(0, 0.0)
        # the segments are [seg_start[t], seg_start[t+1] - 1]; uncovered gaps (value 0) never raise s2
        seg_end = np.empty_like(seg_start)
        seg_end[:-1] = seg_start[1:] - 1
        seg_end[-1] = p.n_db - 1
        half = p.window // 2
        outside = (seg_start < best - half) | (seg_end > best + half)
        s2 = float(values[outside].max()) if outside.any() else 0.0
        ratio = float(s_best / s2) if s2 > 0.0 else float("inf")
        return ConeResult(best, ratio)

    def scores(self) -> np.ndarray:
        """The last step's dense cone scores ``s[i, :]`` (Eq. 5, divided by ``n_q``), shape ``[n_db]``."""
        out = np.zeros(self._p.n_db)
        seg_start = np.asarray(self._segments[0], dtype=np.int64)
        values = np.asarray(self._segments[1], dtype=np.float64)
        if seg_start.size:
            lengths = np.diff(np.append(seg_start, self._p.n_db))
            out[seg_start[0]:] = np.repeat(values, lengths)
        return out / self._p.n_q


def _check_similarity(similarity: np.ndarray) -> np.ndarray:
    s = np.asarray(similarity, dtype=np.float64)
    if s.ndim != 2 or s.shape[1] == 0:
        raise MatcherInputError(f"cone_match: similarity must be a 2-D [n_queries, n_db] array with n_db >= 1, "
                                f"got shape {s.shape}")
    if s.size and (not np.all(np.isfinite(s)) or s.min() < 0):
        bad = np.argwhere(~np.isfinite(s) | (s < 0))[0]
        raise MatcherInputError(f"cone_match: similarities must be finite and >= 0; first bad entry at "
                                f"(query {int(bad[0])}, db {int(bad[1])}) = {s[bad[0], bad[1]]!r}")
    return s


def cone_match(similarity: np.ndarray, *, n_q: int = 10, v_min: float = 0.4, v_max: float = 2.5,
               window: int = 10, cone_hits: int | None = 1, return_scores: bool = False
               ) -> tuple[np.ndarray, np.ndarray] | tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cone-match every row of a dense ``[n_queries, n_db]`` similarity array, online (row ``i`` uses rows
    ``<= i`` only), counting each row's ``cone_hits`` strongest entries (default 1; ``None`` = every
    nonzero, e.g. a top-K row used whole).

    Returns ``best`` (int64 ``[n_queries]``, the first-index argmax of the cone scores) and ``ratio``
    (float64, the windowed uniqueness ratio: ``inf`` when nothing scores outside ``best +- window // 2``,
    ``0.0`` when the best score is 0). Answer ``best[i]`` when ``ratio[i] > mu``, else abstain
    (:func:`decide`). With ``return_scores=True`` also the dense cone scores ``[n_queries, n_db]``.
    Bit-identical to feeding each row's nonzeros to :meth:`ConeMatcher.step`.
    """
    s = _check_similarity(similarity)
    matcher = ConeMatcher(s.shape[1], n_q=n_q, v_min=v_min, v_max=v_max, window=window, cone_hits=cone_hits)
    n = s.shape[0]
    best = np.zeros(n, dtype=np.int64)
    ratio = np.zeros(n, dtype=np.float64)
    scores = np.zeros(s.shape) if return_scores else None
    for i in range(n):
        nz = np.flatnonzero(s[i])
        best[i], ratio[i] = matcher.step(nz, s[i, nz])
        if scores is not None:
            scores[i] = matcher.scores()
    if scores is not None:
        return best, ratio, scores
    return best, ratio


def uniqueness_ratio(scores: np.ndarray, *, window: int = 10) -> tuple[int, float]:
    """docs/algorithms.md section 7 on one dense score row: ``(best, ratio)`` with the first-index argmax ``best``.

    Useful for matchers that produce dense scores themselves; same conventions as :func:`cone_match`.
    """
    s = np.asarray(scores, dtype=np.float64)
    if s.ndim != 1 or s.size == 0:
        raise MatcherInputError(f"uniqueness_ratio: scores must be a non-empty 1-D array, got shape {s.shape}")
    if isinstance(window, bool) or not isinstance(window, (int, np.integer)) or window < 0:
        raise MatcherInputError(f"uniqueness_ratio: window must be an integer >= 0, got {window!r}")
    best = int(np.argmax(s))
    s_best = float(s[best])
    if not s_best > 0.0:
        return best, 0.0
    half = int(window) // 2
    outside = np.concatenate((s[:max(0, best - half)], s[best + half + 1:]))
    s2 = float(outside.max()) if outside.size else 0.0
    if s2 <= 0.0:
        return best, float("inf")
    return best, s_best / s2


def decide(best: np.ndarray | int, ratio: np.ndarray | float, mu: float = 1.2) -> np.ndarray:
    """The answer rule: ``best`` where ``ratio > mu``, else ``-1`` (abstain). Works on scalars and arrays."""
    b = np.asarray(best, dtype=np.int64)
    r = np.asarray(ratio, dtype=np.float64)
    return np.where(r > mu, b, -1)
