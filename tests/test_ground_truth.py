"""GroundTruth: builders, CSR storage, matrix round trips (axis order [n_db, n_q]) and bad input."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from placebench.errors import GroundTruthError, PlacebenchError
from placebench.ground_truth import GroundTruth


def test_tolerance_windows_clipped_at_both_ends():
    gt = GroundTruth.from_tolerance(10, 10, 3)
    assert gt.positives(0).tolist() == [0, 1, 2, 3]
    assert gt.positives(1).tolist() == [0, 1, 2, 3, 4]
    assert gt.positives(5).tolist() == [2, 3, 4, 5, 6, 7, 8]
    assert gt.positives(9).tolist() == [6, 7, 8, 9]
    assert gt.rule == "tolerance=3" and gt.centres.tolist() == list(range(10))
    assert GroundTruth.from_tolerance(4, 4, 0).all_positives()[2].tolist() == [2]
    # a tolerance wider than the database covers all of it, never more
    assert GroundTruth.from_tolerance(3, 3, 50).positives(1).tolist() == [0, 1, 2]


def test_tolerance_with_mapping_and_no_match():
    gt = GroundTruth.from_tolerance(4, 6, 1, mapping=[0, -1, 5, 2], soft_tolerance=2)
    assert [p.tolist() for p in gt.all_positives()] == [[0, 1], [], [4, 5], [1, 2, 3]]
    assert [p.tolist() for p in gt.all_positives(soft=True)] == [[0, 1, 2], [], [3, 4, 5], [0, 1, 2, 3, 4]]
    assert gt.has_positive().tolist() == [True, False, True, True]


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 40), st.integers(1, 40), st.integers(0, 8), st.integers(0, 10_000))
def test_tolerance_equals_definition(n_q, n_db, tol, seed):
    rng = np.random.default_rng(seed)
    mapping = rng.integers(-1, n_db, n_q)
    gt = GroundTruth.from_tolerance(n_q, n_db, tol, mapping=mapping)
    for i, m in enumerate(mapping):
        want = [] if m < 0 else [j for j in range(n_db) if abs(j - m) <= tol]
        assert gt.positives(i).tolist() == want


@pytest.mark.parametrize(("kwargs", "message"), [
    ({"n_queries": 3, "n_db": 4, "tolerance": 1}, "needs as many queries as database images"),
    ({"n_queries": 3, "n_db": 4, "tolerance": 1, "mapping": [0, 1]}, "mapping has 2 entries for 3 queries"),
    ({"n_queries": 2, "n_db": 4, "tolerance": 1, "mapping": [0, 4]}, r"mapping of query 1 is 4, outside \[0, 4\)"),
    ({"n_queries": 2, "n_db": 4, "tolerance": 1, "mapping": [0, -2]}, "outside"),
    ({"n_queries": 2, "n_db": 4, "tolerance": 1, "mapping": [0.5, 1]}, "integer database indices"),
    ({"n_queries": 2, "n_db": 2, "tolerance": -1}, "tolerance must be >= 0"),
    ({"n_queries": 2, "n_db": 2, "tolerance": 2, "soft_tolerance": 1}, "soft_tolerance >= tolerance"),
])
def test_tolerance_bad_input(kwargs, message):
    with pytest.raises(GroundTruthError, match=message):
        GroundTruth.from_tolerance(**kwargs)


def test_lists_are_sorted_and_deduplicated():
    gt = GroundTruth.from_lists([[3, 1, 1], [], np.array([2.0])], 5, soft=[[1, 3, 4], [0], [2]])
    assert [p.tolist() for p in gt.all_positives()] == [[1, 3], [], [2]]
    assert gt.positives(1, soft=True).tolist() == [0] and gt.positives(0).dtype == np.int64
    assert len(gt) == gt.n_queries == 3 and gt.n_db == 5


@pytest.mark.parametrize(("hard", "soft", "message"), [
    ([[0, 5]], None, r"hard positive 5 of query 0 is outside the database index range \[0, 5\)"),
    ([[], [-1]], None, "hard positive -1 of query 1 is outside"),
    ([[1.5]], None, "must be integer indices"),
    ([[np.nan]], None, "must be integer indices"),
    ([[1]], [[2]], "soft positives of query 0 must include its hard positives"),
    ([[1], [2]], [[1]], "soft ground truth has 1 queries, hard has 2"),
    ([[1]], [[7]], "soft positive 7 of query 0 is outside"),
])
def test_lists_bad_input(hard, soft, message):
    with pytest.raises(GroundTruthError, match=message) as info:
        GroundTruth.from_lists(hard, 5, soft)
    assert isinstance(info.value, PlacebenchError)


def test_empty_database_refused():
    with pytest.raises(GroundTruthError, match="non-empty database"):
        GroundTruth([[]], 0)
    with pytest.raises(GroundTruthError, match="non-empty database"):
        GroundTruth.from_tolerance(1, 0, 1, mapping=[-1])


def test_matrix_round_trip_axis_order():
    hard = np.zeros((5, 3), bool)  # [n_db, n_q]
    hard[[0, 1], 0] = True
    hard[4, 2] = True
    soft = hard.copy()
    soft[2, 0] = True
    gt = GroundTruth.from_matrix(hard, soft)
    assert gt.n_db == 5 and gt.n_queries == 3
    assert gt.positives(0).tolist() == [0, 1] and gt.positives(1).size == 0 and gt.positives(2).tolist() == [4]
    np.testing.assert_array_equal(gt.to_matrix(), hard)
    np.testing.assert_array_equal(gt.to_matrix(soft=True), soft)
    assert GroundTruth.from_matrix(gt.to_matrix(), gt.to_matrix(soft=True)) == gt
    # soft is widened to include hard
    only_hard_in_soft = GroundTruth.from_matrix(hard, np.zeros_like(hard))
    np.testing.assert_array_equal(only_hard_in_soft.to_matrix(soft=True), hard)


def test_matrix_bad_input():
    with pytest.raises(GroundTruthError, match="must be 2-D"):
        GroundTruth.from_matrix(np.zeros(4, bool))
    with pytest.raises(GroundTruthError, match=r"GTsoft shape \(3, 2\) differs from GThard shape \(2, 3\)"):
        GroundTruth.from_matrix(np.zeros((2, 3), bool), np.zeros((3, 2), bool))


def test_radius_and_its_errors():
    q = np.array([[0.0, 0.0], [100.0, 0.0]])
    db = np.array([[0.0, 25.0], [0.0, 25.0001], [3.0, 4.0], [90.0, 0.0]])
    gt = GroundTruth.from_radius(q, db, 25.0, soft_radius=30.0)
    assert gt.positives(0).tolist() == [0, 2]  # <= radius, inclusive
    assert gt.positives(0, soft=True).tolist() == [0, 1, 2]
    assert gt.positives(1).tolist() == [3] and gt.rule == "radius=25m"
    with pytest.raises(GroundTruthError, match="query positions contain NaN or inf"):
        GroundTruth.from_radius(np.array([[np.nan, 0.0]]), db, 25)
    with pytest.raises(GroundTruthError, match="database positions contain NaN or inf"):
        GroundTruth.from_radius(q, np.array([[np.inf, 0.0]]), 25)
    with pytest.raises(GroundTruthError, match="non-empty"):
        GroundTruth.from_radius(q, np.zeros((0, 2)), 25)
    with pytest.raises(GroundTruthError, match="radius must be > 0"):
        GroundTruth.from_radius(q, db, -1)


def test_positives_index_errors_subset_and_equality():
    gt = GroundTruth.from_tolerance(6, 6, 1, soft_tolerance=2)
    with pytest.raises(IndexError):
        gt.positives(6)
    with pytest.raises(IndexError):
        gt.positives(-1)
    sub = gt.subset([5, 0])
    assert [p.tolist() for p in sub.all_positives()] == [[4, 5], [0, 1]] and sub.has_soft
    assert sub.positives(0, soft=True).tolist() == [3, 4, 5]
    assert gt == GroundTruth.from_tolerance(6, 6, 1, soft_tolerance=2)
    assert gt != GroundTruth.from_tolerance(6, 6, 1)
    assert gt != GroundTruth.from_tolerance(6, 6, 2, soft_tolerance=2)
    assert "n_queries=6" in repr(gt)


def test_large_ground_truth_is_cheap():
    """250,000 frame-aligned queries with soft windows: CSR arrays, no per-query Python objects."""
    gt = GroundTruth.from_tolerance(250_000, 250_000, 5, soft_tolerance=10)
    assert gt.positives(0).tolist() == list(range(6)) and gt.positives(249_999).size == 6
    assert gt.positives(125_000, soft=True).size == 21
    offsets, indices = gt._hard
    assert offsets.shape == (250_001,) and indices.dtype == np.int64


def test_equality_needs_the_same_number_of_queries():
    full = GroundTruth.from_lists([[0], [1], []], n_db=5)
    assert full == GroundTruth.from_lists([[0], [1], []], n_db=5)
    assert full != GroundTruth.from_lists([[0], [1]], n_db=5)
    assert GroundTruth.from_lists([[], []], n_db=5) != GroundTruth.from_lists([[]], n_db=5)
    assert full != GroundTruth.from_lists([[0], [1], []], n_db=6)
