"""The compiled exact re-rank (baselines/index/pairwise_sums.py) equals numpy bit for bit, its selection equals
brute force, its failure paths fall back to numpy's sum, and ExactIndex stays exact either way."""

from __future__ import annotations

import sys
import warnings

import numpy as np
import pytest

from baselines.index import kernels

pytestmark = pytest.mark.skipif(kernels.compiled_sums() is None,
                                reason="numba is not installed (or the compiled kernels failed their check)")

EDGE_LENGTHS = (*range(1, 70), 127, 128, 129, 135, 136, 137, 255, 256, 257, 1000, 1001, 2560, 4096, 8191, 8192,
                8193, 20_480, 65_537)


def _python_pairwise(x: list[float]) -> float:
    """numpy's pairwise float64 sum, transcribed on Python floats: blocks of at most 128 in 8 interleaved
    accumulators, combined ((r0+r1)+(r2+r3))+((r4+r5)+(r6+r7)), the rest one by one; longer blocks split at
    n/2 rounded down to a multiple of 8; fewer than 8 summed from 0."""
    n = len(x)
    if n < 8:
        total = 0.0
        for v in x:
            total += v
        return total
    if n <= 128:
        r = x[:8]
        end = n - n % 8
        for i in range(8, end, 8):
            r = [r[j] + x[i + j] for j in range(8)]
        total = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]))
        for v in x[end:]:
            total += v
        return total
    half = n // 2
    half -= half % 8
    return _python_pairwise(x[:half]) + _python_pairwise(x[half:])


def _plan_sum(x: np.ndarray, leaves: np.ndarray, program: np.ndarray) -> float:
    """Evaluate a summation plan on Python floats."""
    sums = [_python_pairwise(x[s:s + n].tolist()) for s, n in leaves.tolist()]
    stack: list[float] = []
    for step in program.tolist():
        if step >= 0:
            stack.append(sums[step])
        else:
            b, a = stack.pop(), stack.pop()
            stack.append(a + b)
    assert len(stack) == 1
    return stack[0]


@pytest.mark.parametrize("n", EDGE_LENGTHS)
def test_the_summation_plan_is_numpys_tree(n: int) -> None:
    from baselines.index.pairwise_sums import summation_plan

    leaves, program, levels = summation_plan(n)
    assert leaves[:, 0].tolist() == np.concatenate([[0], np.cumsum(leaves[:, 1])[:-1]]).tolist()  # contiguous
    assert int(leaves[:, 1].sum()) == n and leaves[:, 1].max() <= 128
    assert (leaves[:, 0] % 8 == 0).all()  # every leaf starts on a multiple of 8, as numpy's splits do
    assert not leaves.flags.writeable and not program.flags.writeable
    x = np.random.default_rng(n).standard_normal(n) ** 2 * 10.0 ** np.random.default_rng(n).integers(-8, 8, n)
    assert _plan_sum(x, leaves, program) == x.sum() == _python_pairwise(x.tolist())
    # perfect: n = m 2^h, every halving exact (m a multiple of 8) and stopping at m (m <= 128 < 2m, or h = 0)
    perfect = any(n == m << h and m % 8 == 0 and m <= 128 and (h == 0 or m > 64)
                  for h in range(20) for m in (n >> h,))
    assert (levels >= 0) == perfect, (n, levels)
    if levels >= 0:  # the level-by-level combination is the tree's own
        assert len(leaves) == 2 ** levels and len(set(leaves[:, 1].tolist())) == 1
        sums = [_python_pairwise(x[s:s + m].tolist()) for s, m in leaves.tolist()]
        while len(sums) > 1:
            sums = [sums[i] + sums[i + 1] for i in range(0, len(sums), 2)]
        assert sums[0] == x.sum()


@pytest.mark.parametrize(("n", "levels"), [(8, 0), (128, 0), (320, 2), (1280, 4), (2560, 5), (4096, 5),
                                           (9216, 7), (20_480, 8), (136, -1), (1000, -1), (127, -1)])
def test_common_dimensions_are_perfect_trees(n: int, levels: int) -> None:
    from baselines.index.pairwise_sums import summation_plan

    assert summation_plan(n)[2] == levels


def test_the_summation_plan_refuses_an_empty_row() -> None:
    from baselines.index.pairwise_sums import summation_plan

    with pytest.raises(ValueError, match="n >= 1"):
        summation_plan(0)


@pytest.mark.parametrize("read_only", [False, True])
@pytest.mark.parametrize("query_dtype", [np.float64, np.float32])
def test_exact_rows_equal_numpys_sum_bit_for_bit(read_only: bool, query_dtype: type) -> None:
    """Every edge length and some random ones, magnitudes from 1e-20 to 1e20, rows repeated and out of order;
    float32 queries as the float64 numbers they are (exact_rows takes float64 queries only)."""
    sums = kernels.compiled_sums()
    rng = np.random.default_rng(7)
    for dim in (*EDGE_LENGTHS, *rng.integers(1, 3000, 20).tolist()):
        db = (rng.standard_normal((9, dim)) * 10.0 ** rng.integers(-20, 20, (9, 1))).astype(np.float32)
        db.flags.writeable = not read_only
        q = (rng.standard_normal(dim) * 10.0 ** float(rng.integers(-2, 3))).astype(query_dtype).astype(np.float64)
        rows = np.array([8, 0, 3, 3, 5], dtype=np.int64)
        reference = ((db[rows].astype(np.float64) - q.astype(np.float64)) ** 2).sum(axis=1)
        np.testing.assert_array_equal(sums.exact_rows(db, rows, q, *sums.summation_plan(dim)), reference)
    assert sums.exact_rows(db, np.empty(0, np.int64), q, *sums.summation_plan(dim)).shape == (0,)


def test_the_kernels_take_only_the_types_they_were_compiled_for() -> None:
    """One compiled variant per query type (numba would otherwise compile another, for seconds, inside a
    search): other dtypes and layouts are a TypeError, and kernels._exact_sq_of converts before calling."""
    sums = kernels.compiled_sums()
    db = np.ones((4, 16), np.float32)
    plan = sums.summation_plan(16)
    rows = np.array([0, 1], dtype=np.int64)
    for bad_db, bad_q in ((db.astype(np.float64), np.zeros(16)), (db, np.zeros(32)[::2]),
                          (np.ones((4, 32), np.float32)[:, ::2], np.zeros(16)), (db, np.zeros(16, "f2"))):
        with pytest.raises(TypeError, match="No matching definition"):
            sums.exact_rows(bad_db, rows, bad_q, *plan)
    np.testing.assert_array_equal(kernels._exact_sq_of(db, rows.astype(np.int32), np.zeros(32)[::2]), [16.0, 16.0])


def test_exact_rows_refuse_rows_outside_the_database_and_a_query_of_another_length() -> None:
    sums = kernels.compiled_sums()
    db = np.ones((4, 16), np.float32)
    plan = sums.summation_plan(16)
    for bad in (4, -1):
        with pytest.raises(IndexError, match="outside the database"):
            sums.exact_rows(db, np.array([0, bad], dtype=np.int64), np.zeros(16), *plan)
    with pytest.raises(ValueError, match="dimension"):
        sums.exact_rows(db, np.array([0], dtype=np.int64), np.zeros(15), *sums.summation_plan(15))


def test_the_dispatcher_takes_any_array_layout_and_dtype() -> None:
    """kernels._exact_sq_of: the compiled sum for C-contiguous float32 databases, copies of odd queries and row
    lists, numpy's sum for anything else (float16, a strided view): the same numbers every time."""
    rng = np.random.default_rng(3)
    db = rng.standard_normal((30, 300)).astype(np.float32)
    q = rng.standard_normal(600)[::2]  # strided query
    rows = np.arange(30, dtype=np.int32)[::3]  # strided int32 rows
    reference = ((db[rows].astype(np.float64) - q) ** 2).sum(axis=1)
    np.testing.assert_array_equal(kernels._exact_sq_of(db, rows, q), reference)
    np.testing.assert_array_equal(kernels._exact_sq_of(np.asfortranarray(db), rows, q), reference)
    half = db.astype(np.float16)
    np.testing.assert_array_equal(kernels._exact_sq_of(half, rows, q),
                                  ((half[rows].astype(np.float64) - q) ** 2).sum(axis=1))


def _brute(db: np.ndarray, q: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    e = ((db.astype(np.float64) - q.astype(np.float64)) ** 2).sum(axis=1)
    order = np.lexsort((np.arange(len(db)), e))[:k]
    return order, e[order]


def _top_k(db: np.ndarray, q: np.ndarray, k: int):
    from baselines.index import ExactIndex

    index = ExactIndex(db)
    sums = index._sums
    q32 = np.ascontiguousarray(q, dtype=np.float32)
    return sums.top_k(index._kernel_db, db @ q32, index._sqnorms, q, k, index._tau_scan, *index._plan)


@pytest.mark.parametrize("k", [1, 2, 5, 17, 64])
def test_top_k_equals_brute_force_with_ties_and_crowds(k: int) -> None:
    """Duplicated rows (ties go to the lower index), a crowd of near-identical rows where the bound excludes
    nothing, and random rows; float32 and float64 queries; the re-rank count is never below k."""
    rng = np.random.default_rng(k)
    dim = 300
    base = rng.standard_normal(dim).astype(np.float32)
    crowd = base + rng.standard_normal((80, dim)).astype(np.float32) * np.float32(1e-4)
    spread = rng.standard_normal((80, dim)).astype(np.float32)
    db = np.vstack([crowd, spread])
    db[[3, 50, 120]] = db[10]
    for q in (db[10], base, spread[4] + np.float32(0.01), rng.standard_normal(dim)):
        for query in (q.astype(np.float32), q.astype(np.float64)):
            idx, sq, ok, reranked = _top_k(db, query, k)
            want_idx, want_sq = _brute(db, query, k)
            assert ok and k <= reranked <= len(db)
            assert idx.tolist() == want_idx.tolist()
            np.testing.assert_array_equal(sq, want_sq)


def test_top_k_reranks_every_row_when_the_scan_overflows() -> None:
    """Rows near float32's largest values: their float32 dot products overflow to inf, so the bound says
    nothing and every row is re-ranked (exact float64 distances still tell them apart)."""
    db = np.full((6, 8), 3e37, np.float32)
    db[2] *= np.float32(0.5)
    db[4, 0] = np.float32(1e37)
    q = np.full(8, 2e37, np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # numpy's overflow in the scan itself
        idx, sq, ok, reranked = _top_k(db, q, 2)
    assert ok and reranked == 6
    want_idx, want_sq = _brute(db, q, 2)
    assert idx.tolist() == want_idx.tolist()
    np.testing.assert_array_equal(sq, want_sq)


def test_top_k_reports_a_query_that_is_not_finite() -> None:
    db = np.eye(4, dtype=np.float32)
    q = np.array([0.0, np.nan, 0.0, 0.0], np.float32)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        idx, sq, ok, reranked = _top_k(db, q, 2)
    assert not ok and idx.shape == sq.shape == (0,) and reranked == 0


@pytest.fixture
def fresh_kernel_caches():
    """Forget the process's loaded-and-checked kernels before and after the test."""
    from baselines.index import pairwise_sums

    kernels.compiled_sums.cache_clear()
    yield pairwise_sums
    kernels.compiled_sums.cache_clear()


def test_kernels_that_differ_from_numpy_here_are_not_used(monkeypatch, fresh_kernel_caches) -> None:
    """The check against numpy fails (a numpy that sums in another order, a compiler that fuses): a warning
    naming what differed, numpy's sum instead, and ExactIndex still exact."""
    from baselines.index import ExactIndex

    monkeypatch.setattr(fresh_kernel_caches, "_self_check", lambda kernels: "dimension 3: [1.0] != numpy's [2.0]")
    with pytest.warns(RuntimeWarning, match=r"differs from numpy's sum .*dimension 3.*uses numpy's sum instead"):
        assert kernels.compiled_sums() is None
    db = np.random.default_rng(0).standard_normal((50, 40)).astype(np.float32)
    index = ExactIndex(db)
    assert index._sums is None
    idx, dist = index.search(db[7], 3)
    want_idx, want_sq = _brute(db, db[7], 3)
    assert idx.tolist() == want_idx.tolist()
    np.testing.assert_array_equal(dist, np.sqrt(want_sq))


def test_without_numba_the_index_sums_with_numpy(monkeypatch, fresh_kernel_caches) -> None:
    import baselines.index
    from baselines.index import ExactIndex

    monkeypatch.setitem(sys.modules, "numba", None)  # importing it raises ModuleNotFoundError
    monkeypatch.delitem(sys.modules, "baselines.index.pairwise_sums")
    monkeypatch.delattr(baselines.index, "pairwise_sums")
    assert kernels.compiled_sums() is None
    db = np.random.default_rng(1).standard_normal((50, 40)).astype(np.float32)
    assert ExactIndex(db)._sums is None
    idx, _ = ExactIndex(db).search(db[9], 4)
    assert idx.tolist() == _brute(db, db[9], 4)[0].tolist()


def test_kernels_that_cannot_be_loaded_fall_back_with_a_warning(monkeypatch, fresh_kernel_caches) -> None:
    """numba refuses to cache (no writable cache directory: a RuntimeError when the module is imported): a
    warning that says where numba caches, and numpy's sum."""
    import types

    import baselines.index

    broken = types.ModuleType("baselines.index.pairwise_sums")

    def checked():
        raise RuntimeError("cannot cache function 'exact_rows': no locator available for file")

    broken.checked = checked
    monkeypatch.setitem(sys.modules, "baselines.index.pairwise_sums", broken)
    monkeypatch.setattr(baselines.index, "pairwise_sums", broken, raising=False)
    with pytest.warns(RuntimeWarning, match=r"no locator available.*NUMBA_CACHE_DIR"):
        assert kernels.compiled_sums() is None
