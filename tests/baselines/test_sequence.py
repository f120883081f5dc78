"""The cone sequence matcher against a literal transcription of ALGORITHMS.md sections 6 and 7."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from baselines.sequence import ConeMatcher, cone_match, decide, uniqueness_ratio
from placebench.errors import MatcherInputError, PlacebenchError


def strongest_hits(S: np.ndarray, cone_hits: int | None) -> np.ndarray:
    """Section 6's hits: each row's ``cone_hits`` largest nonzero entries (ties to the lower index), the rest 0."""
    if cone_hits is None:
        return S.copy()
    H = np.zeros_like(S)
    for k, row in enumerate(S):
        ranked = sorted((x for x in range(row.size) if row[x] > 0), key=lambda x: (-row[x], x))
        for x in ranked[:cone_hits]:
            H[k, x] = row[x]
    return H


def brute_force(S: np.ndarray, n_q: int = 10, v_min: float = 0.4, v_max: float = 2.5, window: int = 10,
                cone_hits: int | None = 1):
    """ALGORITHMS 6 (revised: the top-``cone_hits`` hits of each row) and 7 written out loop by loop
    (scores, best, ratio)."""
    S = strongest_hits(S, cone_hits)
    n, N = S.shape
    scores = np.zeros((n, N))
    best = np.zeros(n, dtype=np.int64)
    ratio = np.zeros(n)
    for i in range(n):
        k_lo = max(0, i - n_q + 1)
        for j in range(N):
            total = 0.0
            for k in range(k_lo, i + 1):
                delta = i - k
                if delta == 0:
                    lo = hi = j
                else:
                    lo = max(0, math.trunc(j - delta * v_max))
                    hi = math.trunc(j - delta * v_min)
                for x in range(lo, hi + 1):
                    total += S[k, x]
            scores[i, j] = total / n_q
        row = scores[i]
        j_star = max(range(N), key=lambda j: (row[j], -j))  # first index on ties
        s_star = row[j_star]
        half = window // 2
        outside = [row[j] for j in range(N) if j < j_star - half or j > j_star + half]
        s2 = max(outside) if outside else 0.0
        best[i] = j_star
        if s_star == 0:
            ratio[i] = 0.0
        elif s2 == 0:
            ratio[i] = math.inf
        else:
            ratio[i] = s_star / s2
    return scores, best, ratio


def sparse_topk(rng: np.random.Generator, n: int, N: int, k: int, dyadic: bool) -> np.ndarray:
    """Random similarity rows with ``k`` nonzeros each (dyadic values make every float sum exact)."""
    S = np.zeros((n, N))
    for i in range(n):
        cols = rng.choice(N, size=min(k, N), replace=False)
        if dyadic:
            S[i, cols] = rng.integers(1, 9, size=cols.size) / 4.0
        else:
            S[i, cols] = rng.uniform(0.05, 2.0, size=cols.size)
    return S


@pytest.mark.parametrize("cone_hits", [1, 2, 5, None])
@pytest.mark.parametrize("seed", range(6))
def test_exact_on_dyadic_values_including_ties(seed: int, cone_hits: int | None) -> None:
    # values k/4 make every sum exact, so many exact ties between different cones (and between the hits
    # of one row: the lower index is the stronger) occur
    rng = np.random.default_rng(seed)
    n, N = int(rng.integers(5, 30)), int(rng.integers(1, 45))
    S = sparse_topk(rng, n, N, k=int(rng.integers(1, 6)), dyadic=True)
    ref_scores, ref_best, ref_ratio = brute_force(S, cone_hits=cone_hits)
    best, ratio, scores = cone_match(S, return_scores=True, cone_hits=cone_hits)
    np.testing.assert_array_equal(scores, ref_scores)
    np.testing.assert_array_equal(best, ref_best)
    # the matcher takes the ratio before dividing by n_q: equal up to one rounding
    np.testing.assert_allclose(ratio, ref_ratio, rtol=1e-15)


@pytest.mark.parametrize("params", [dict(), dict(n_q=4, v_min=0.5, v_max=1.5, window=4),
                                    dict(n_q=1, window=0), dict(n_q=7, v_min=0.0, v_max=3.0, window=15),
                                    dict(n_q=3, v_min=1.0, v_max=1.0, window=3)])
@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("cone_hits", [1, 5])
def test_random_continuous_values(params: dict, seed: int, cone_hits: int) -> None:
    rng = np.random.default_rng(100 + seed)
    S = sparse_topk(rng, 25, 60, k=5, dyadic=False)
    S[rng.random(S.shape) < 0.02] = 0.3  # a few extra hits
    ref_scores, ref_best, ref_ratio = brute_force(S, cone_hits=cone_hits, **params)
    best, ratio, scores = cone_match(S, return_scores=True, cone_hits=cone_hits, **params)
    np.testing.assert_allclose(scores, ref_scores, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(best, ref_best)
    np.testing.assert_allclose(ratio, ref_ratio, rtol=1e-12)


@pytest.mark.parametrize("cone_hits", [1, None])
def test_dense_rows(cone_hits: int | None) -> None:
    rng = np.random.default_rng(7)
    S = rng.uniform(0, 1, size=(14, 33))
    S[S < 0.3] = 0
    ref_scores, ref_best, ref_ratio = brute_force(S, n_q=5, cone_hits=cone_hits)
    best, ratio, scores = cone_match(S, n_q=5, return_scores=True, cone_hits=cone_hits)
    np.testing.assert_allclose(scores, ref_scores, rtol=1e-12)
    np.testing.assert_array_equal(best, ref_best)
    np.testing.assert_allclose(ratio, ref_ratio, rtol=1e-12)


def test_sequence_start_uses_available_rows_and_divides_by_n_q() -> None:
    S = np.zeros((3, 20))
    S[0, 4] = 1.0
    S[1, 6] = 1.0
    S[2, 8] = 1.0
    best, ratio, scores = cone_match(S, return_scores=True)
    # row 0: only itself, divided by the constant n_q = 10 (no warm-up)
    assert best[0] == 4 and scores[0, 4] == pytest.approx(0.1)
    assert ratio[0] == math.inf  # nothing outside [4-5, 4+5] scores
    # row 2 at j=8: delta=0 hits x=8, delta=1 interval [8-2.5, 8-0.4] -> [5, 7] holds 6, delta=2 [3, 7] holds 4
    assert scores[2, 8] == pytest.approx(0.3)
    assert best[2] == 8


def test_window_drops_rows_older_than_n_q() -> None:
    S = np.zeros((5, 30))
    S[0, 0] = 5.0  # only visible while i - 0 < n_q
    S[1:, 20] = 1.0
    _, _, scores = cone_match(S, n_q=3, return_scores=True)
    assert scores[2].max() > 0 and scores[2, :20].sum() > 0
    # at i = 3 row 0 has left the window: only x=20 entries remain, cones reach j >= 20 only
    assert scores[3, :20].sum() == 0


def test_database_border_and_truncation_quirk() -> None:
    # delta = 1, j = 0: j - 0.4 = -0.4 truncates to hi = 0 (the C++ int cast), so x = 0 of the previous
    # row counts for j = 0; floor would make the interval empty.
    S = np.zeros((2, 12))
    S[0, 0] = 1.0
    _, _, scores = cone_match(S, return_scores=True)
    assert scores[1, 0] == pytest.approx(0.1)
    assert scores[1, 1] == pytest.approx(0.1)  # j=1: [max(0, T(-1.5)), T(0.6)] = [0, 0]
    ref, _, _ = brute_force(S)
    np.testing.assert_allclose(scores, ref)
    # the upper border: a hit at the last index still counts and nothing goes past n_db - 1
    S = np.zeros((4, 9))
    S[:, 8] = 1.0
    best, ratio, scores = cone_match(S, return_scores=True)
    assert best.tolist() == [8, 8, 8, 8]
    assert scores.shape == (4, 9)
    assert np.isinf(ratio).all()  # earlier rows' x=8 only reach j >= 9: nothing outside [3, 8] scores


def test_zero_best_score_abstains() -> None:
    S = np.zeros((3, 10))
    best, ratio = cone_match(S)
    assert ratio.tolist() == [0.0, 0.0, 0.0]
    assert (decide(best, ratio, mu=0.0) == -1).all()
    # hits that fall outside every cone (x > j for all earlier rows' intervals) do not score at delta >= 1
    m = ConeMatcher(10)
    assert m.step([9], [1.0]).best == 9
    r = m.step([], [])
    # the previous row's x=9 reaches no j (j - 0.4 >= 9 needs j >= 10): nothing scores
    assert r == (0, 0.0)


def test_empty_complement_gives_infinite_ratio() -> None:
    S = np.zeros((2, 11))  # window 10 excludes [j*-5, j*+5]: 11 indices cover the whole database
    S[0, 3] = 1.0
    S[1, 9] = 2.0
    _, ratio = cone_match(S)
    assert ratio.tolist() == [math.inf, math.inf]
    # one more database frame and the complement is no longer empty (when both hits count)
    S = np.zeros((1, 12))
    S[0, 0] = 2.0
    S[0, 11] = 1.0
    _, ratio = cone_match(S, cone_hits=2)
    assert ratio[0] == pytest.approx(2.0)
    _, ratio = cone_match(S)  # the default counts the row's top-1 hit only
    assert ratio[0] == math.inf


def test_ties_take_first_index() -> None:
    S = np.zeros((1, 40))
    S[0, 30] = 1.0
    S[0, 10] = 1.0
    best, ratio = cone_match(S, cone_hits=None)
    assert best[0] == 10 and ratio[0] == pytest.approx(1.0)
    assert decide(best, ratio, mu=1.2)[0] == -1
    # between equal hits of one row the lower index is the top-1 hit
    best, ratio = cone_match(S, cone_hits=1)
    assert best[0] == 10 and ratio[0] == math.inf


def test_incremental_equals_batch_bitwise() -> None:
    rng = np.random.default_rng(3)
    n, N, K = 60, 200, 5
    idx = np.stack([rng.choice(N, K, replace=False) for _ in range(n)])
    val = rng.uniform(0.1, 3.0, size=(n, K))
    dense = np.zeros((n, N))
    np.put_along_axis(dense, idx, val, axis=1)
    best, ratio, scores = cone_match(dense, n_q=8, window=12, return_scores=True)
    m = ConeMatcher(N, n_q=8, window=12)
    for i in range(n):
        r = m.step(idx[i], val[i])  # top-K order, not sorted: the matcher sorts
        assert r.best == best[i]
        assert r.ratio == ratio[i]
        np.testing.assert_array_equal(m.scores(), scores[i])
    m.reset()
    assert m.step(idx[0], val[0]) == (best[0], ratio[0])


def test_uniqueness_ratio_on_dense_scores() -> None:
    s = np.array([0.0, 1.0, 4.0, 1.0, 0.0, 0.0, 2.0])
    assert uniqueness_ratio(s, window=2) == (2, 2.0)
    assert uniqueness_ratio(s, window=8) == (2, math.inf)
    assert uniqueness_ratio(np.zeros(4)) == (0, 0.0)


def test_decide() -> None:
    assert decide(np.array([3, 4, 5]), np.array([1.2, 1.3, math.inf])).tolist() == [-1, 4, 5]
    assert int(decide(2, 0.0, mu=-1.0)) == 2


@pytest.mark.parametrize("kwargs", [dict(n_q=0), dict(v_min=-0.1), dict(v_min=3.0, v_max=2.0),
                                    dict(window=-1), dict(v_max=math.inf), dict(n_q=2.5)])
def test_bad_parameters(kwargs: dict) -> None:
    with pytest.raises(MatcherInputError):
        ConeMatcher(10, **kwargs)


@pytest.mark.parametrize(("kwargs", "needle"), [
    (dict(v_min="0.5"), "cone matching: v_min must be a finite number >= 0, got str '0.5'"),
    (dict(v_max=True), "cone matching: v_max must be a finite number >= 0, got bool True"),
    (dict(v_min=math.nan), "cone matching: v_min must be a finite number >= 0, got float nan"),
    (dict(n_q=True), "cone matching: n_q must be an integer >= 1, got bool True"),
    (dict(n_q=10.0), "cone matching: n_q must be an integer >= 1, got float 10.0"),
    (dict(window="3"), "cone matching: window must be an integer >= 0, got str '3'"),
])
def test_parameters_of_another_type_are_refused_never_converted(kwargs: dict, needle: str) -> None:
    """``v_min="0.5"`` and ``v_max=True`` were silently converted by ``float()`` (True became speed 1)."""
    with pytest.raises(MatcherInputError) as err:
        ConeMatcher(10, **kwargs)
    assert str(err.value) == needle


def test_bad_inputs() -> None:
    with pytest.raises(MatcherInputError, match="2-D"):
        cone_match(np.zeros(5))
    with pytest.raises(MatcherInputError, match=r"query 1, db 2"):
        cone_match(np.array([[0.0, 1, 0], [0, 0, np.nan]]))
    with pytest.raises(PlacebenchError, match=">= 0"):
        cone_match(-np.ones((2, 2)))
    m = ConeMatcher(5)
    with pytest.raises(MatcherInputError, match="out of range"):
        m.step([5], [1.0])
    with pytest.raises(MatcherInputError, match="duplicate"):
        m.step([1, 1], [1.0, 2.0])
    with pytest.raises(MatcherInputError, match="equal length"):
        m.step([1, 2], [1.0])
    with pytest.raises(MatcherInputError, match="integers"):
        m.step(np.array([1.5]), [1.0])
    assert m.steps == 0  # rejected rows are not recorded


@pytest.mark.parametrize(("spread", "lead"), [(0, 0), (1, 1), (2, 1)])
def test_cone_vertex_leads_a_walk_whose_retrieval_returns_neighbours(spread: int, lead: int) -> None:
    # A property of Eq. 5, not of this implementation: a walk at 1 database frame per query frame whose rows
    # hit the true frame t and its neighbours t +- spread. The cone at delta spans [j - 2.5 delta, j - 0.4 delta]
    # (1.5 delta behind the speed-1 line, 0.6 delta ahead of it), so a vertex one frame ahead of t still holds
    # the earlier rows' hits and gains the neighbours ahead: the best match leads the truth by one frame once
    # the retrieval is diffuse. (On the synthetic hard route, with ImageNet features, the median lead is 1-2.)
    n, N, start = 40, 60, 5
    S = np.zeros((n, N))
    for i in range(n):
        S[i, start + i - spread:start + i + spread + 1] = 1.0
    best, ratio = cone_match(S, cone_hits=None)
    steady = slice(12, n - 12)  # a full window, away from the sequence start and the border
    assert (best[steady] - (start + np.arange(n))[steady] == lead).all()
    assert (ratio[steady] > 1.2).all()
    np.testing.assert_array_equal(best, brute_force(S, cone_hits=None)[1])


@pytest.mark.parametrize("spread", [1, 2])
def test_one_hit_per_row_keeps_the_vertex_on_the_walk(spread: int) -> None:
    # The same walk, its true frame retrieved a little more similar than its neighbours: summing every hit
    # leads the truth by a frame (the cone of a later vertex covers more of each row's hit cluster), the
    # top-1 hit alone (the default, the authors' counting) does not.
    n, N, start = 40, 60, 5
    S = np.zeros((n, N))
    for i in range(n):
        S[i, start + i - spread:start + i + spread + 1] = 0.9
        S[i, start + i] = 1.0
    steady = slice(12, n - 12)
    truth = (start + np.arange(n))[steady]
    assert ((cone_match(S, cone_hits=None)[0][steady] - truth) == 1).all()
    best, ratio = cone_match(S)
    assert (best[steady] == truth).all()
    assert (ratio[steady] > 1.2).all()


GOLDEN = Path(__file__).parent / "data" / "cone_matcher_5_hits_before_cone_hits.npz"
GOLDEN_PARAMS = [dict(), dict(n_q=4, v_min=0.5, v_max=1.5, window=4), dict(n_q=7, v_min=0.0, v_max=3.0, window=15)]


@pytest.mark.parametrize("cone_hits", [5, None])
@pytest.mark.parametrize("case", range(len(GOLDEN_PARAMS)))
def test_five_hits_give_the_answers_of_the_matcher_before_cone_hits_bit_for_bit(case: int, cone_hits) -> None:
    """``cone_hits=5`` on top-5 rows is the matcher as it was before the parameter existed: the golden file
    holds that matcher's (best, ratio) for 150 steps of a walk plus 4 distractors (some hits tied), written
    by the code of the commit before ``cone_hits``."""
    with np.load(GOLDEN) as g:
        idx, val, best, ratio = g[f"idx{case}"], g[f"val{case}"], g[f"best{case}"], g[f"ratio{case}"]
    m = ConeMatcher(300, cone_hits=cone_hits, **GOLDEN_PARAMS[case])
    got = [m.step(idx[i], val[i]) for i in range(len(idx))]
    np.testing.assert_array_equal([r.best for r in got], best)
    np.testing.assert_array_equal([r.ratio for r in got], ratio)  # exact, not approximately


@pytest.mark.parametrize("cone_hits", [1, 2, 3, None])
@pytest.mark.parametrize("dyadic", [True, False])
@pytest.mark.parametrize("seed", range(4))
def test_the_plain_python_window_equals_the_numpy_one_bit_for_bit(seed: int, dyadic: bool, cone_hits) -> None:
    """A window of few entries is evaluated in plain Python (faster than numpy's per-call cost); it must
    give exactly the numpy form's best, ratio and scores at every step, ties included."""
    rng = np.random.default_rng(40 + seed)
    N = int(rng.integers(3, 80))
    S = sparse_topk(rng, 60, N, k=int(rng.integers(1, 4)), dyadic=dyadic)
    m = ConeMatcher(N, n_q=int(rng.integers(1, 11)), window=int(rng.integers(0, 12)), cone_hits=cone_hits)
    small_steps = 0
    for row in S:
        nz = np.flatnonzero(row)
        r = m.step(nz, row[nz])
        small = m._evaluate_small()
        small_scores = m.scores()
        numpy_form = m._evaluate()
        assert numpy_form == r
        np.testing.assert_array_equal(m.scores(), small_scores)
        if small is not None:
            small_steps += 1
            assert small.best == numpy_form.best and small.ratio == numpy_form.ratio
    assert small_steps > 0


@pytest.mark.parametrize(("value", "needle"), [(0, "integer >= 1, got int 0"), (2.5, "got float 2.5"),
                                               (True, "got bool True"), ("1", "got str '1'")])
def test_cone_hits_is_an_integer_of_at_least_one_or_none(value, needle: str) -> None:
    with pytest.raises(MatcherInputError, match=needle):
        ConeMatcher(10, cone_hits=value)
    assert ConeMatcher(10, cone_hits=None).config()["cone_hits"] is None
    assert ConeMatcher(10).config() == {"n_q": 10, "v_min": 0.4, "v_max": 2.5, "window": 10, "cone_hits": 1}


def test_rows_longer_than_the_plain_python_limit_are_checked_and_cut_the_same_way() -> None:
    rng = np.random.default_rng(5)
    x = rng.choice(5000, size=100, replace=False)
    v = rng.uniform(0.1, 2.0, size=100)
    v[7] = v.max() + 1.0
    long_row, short_row = ConeMatcher(5000, cone_hits=3), ConeMatcher(5000, cone_hits=3)
    top = np.argsort(-v)[:3]
    assert long_row.step(x, v) == short_row.step(x[top], v[top])
    with pytest.raises(MatcherInputError, match="duplicate"):
        long_row.step(np.concatenate((x, x[:1])), np.concatenate((v, v[:1])))
    with pytest.raises(MatcherInputError, match="finite"):
        long_row.step(x, np.where(np.arange(100) == 50, np.nan, v))
