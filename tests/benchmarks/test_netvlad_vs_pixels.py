"""The study script's scoring and whitening (the numbers in the issue-8 note come from these)."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.netvlad_vs_pixels import LIKE_DATABASE, main, pca_whiten, score


def test_score_counts_recall_at_1_over_queries_with_a_positive() -> None:
    rng = np.random.default_rng(0)
    db = rng.standard_normal((30, 16))
    q = db[[0, 1, 2, 3]] + 0.01 * rng.standard_normal((4, 16))
    q[3] = db[20]  # query 3 shows place 20, but its labelled positive is 5: a miss
    positives = [np.array([0]), np.array([1, 2]), np.array([], dtype=np.int64), np.array([5])]
    out = score(db, q, positives, sequence=False)
    assert out["R@1"] == pytest.approx(2 / 3, abs=1e-3)  # query 2 has no positive and is not counted
    assert 0.0 < out["max_f1"] <= 1.0 and "seq R@1" not in out
    seq = score(db, q, positives)
    assert 0.0 <= seq["seq R@1"] <= 1.0


def test_pca_whitening_is_fitted_on_the_database_only() -> None:
    rng = np.random.default_rng(1)
    db = rng.standard_normal((50, 8)) @ np.diag([10.0, 5, 2, 1, 1, 1, 0.5, 0.1])
    q = rng.standard_normal((7, 8))
    wd, wq = pca_whiten(db, q, 4)
    assert wd.shape == (50, 4) and wq.shape == (7, 4)
    np.testing.assert_allclose(np.cov(wd, rowvar=False), np.eye(4), atol=1e-6)
    assert pca_whiten(db, q, 500)[0].shape == (50, 8)  # at most the available components


def test_cli_rejects_unknown_conditions() -> None:
    assert set(LIKE_DATABASE) == {"none", "season", "appearance"}
    with pytest.raises(SystemExit):
        main(["--query-like-database", "weather"])
