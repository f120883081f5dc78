"""Every search path of baselines.retrieval returns exactly the brute-force answer (and bad input fails clearly)."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.retrieval import (
    STORAGES,
    ApproximateIndex,
    ExactIndex,
    load_descriptors,
    save_descriptors,
    top_k_agreement,
    write_descriptors,
)
from placebench.errors import DatasetNotFoundError, PlacebenchError, RetrievalInputError


def brute_force(db: np.ndarray, q: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The reference: float64 Euclidean distance to every row, sorted by (distance, index)."""
    d = np.sqrt(((np.asarray(db, dtype=np.float64) - np.asarray(q, dtype=np.float64)) ** 2).sum(axis=1))
    order = np.lexsort((np.arange(len(db)), d))[:k]
    return order, d[order]


def assert_same(result: tuple[np.ndarray, np.ndarray], db: np.ndarray, queries: np.ndarray, k: int) -> None:
    idx, dist = result
    queries = np.atleast_2d(queries)
    idx, dist = np.atleast_2d(idx), np.atleast_2d(dist)
    assert idx.dtype == np.int64 and dist.dtype == np.float64
    for r, q in enumerate(queries):
        ref_i, ref_d = brute_force(db, q, k)
        np.testing.assert_array_equal(idx[r], ref_i)
        np.testing.assert_allclose(dist[r], ref_d, rtol=1e-12, atol=0)


@pytest.fixture(autouse=True, params=["compiled", "numpy"])
def rerank(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Every test here runs twice: with the compiled exact re-rank (baselines/index/pairwise_sums.py) and with
    numpy's, which ExactIndex uses where numba is missing or the kernels' check failed; both must be exact."""
    import baselines.index.exact as exact
    import baselines.index.kernels as kernels

    if request.param == "compiled":
        if kernels.compiled_sums() is None:
            pytest.skip("numba is not installed (or the compiled kernels failed their check): numpy re-rank only")
    else:
        monkeypatch.setattr(exact, "compiled_sums", lambda: None)
        monkeypatch.setattr(kernels, "compiled_sums", lambda: None)
    return request.param


def _count_compiled_reranks(index: ExactIndex, counts: list[int]) -> None:
    """Record how many rows each compiled single query re-ranked exactly (``top_k``'s fourth output)."""
    from types import SimpleNamespace

    sums = index._sums

    def top_k(*args):
        found = sums.top_k(*args)
        counts.append(int(found[3]))
        return found

    index._sums = SimpleNamespace(**{**vars(sums), "top_k": top_k})


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(1234)


@pytest.fixture
def tied_db(rng: np.random.Generator) -> np.ndarray:
    """Random rows with exact duplicates (ties) and a row equal to the query used below."""
    db = rng.standard_normal((200, 48)).astype(np.float32)
    db[[17, 3, 150]] = db[90]  # four identical rows: 3, 17, 90, 150
    db[60] = db[61]
    return db


@pytest.mark.parametrize("scan", ["numpy", "torch"])
@pytest.mark.parametrize("k", [1, 4, 5, 199, 200, 201, 1000])
def test_exact_single_query_matches_brute_force_with_ties(tied_db: np.ndarray, k: int, scan: str) -> None:
    index = ExactIndex(tied_db, scan=scan)
    for q in (tied_db[90], tied_db[90] + 1e-4, tied_db[61], np.zeros(48, np.float32)):
        idx, dist = index.search(q, k)
        assert idx.shape == dist.shape == (min(k, 200),)
        assert_same((idx, dist), tied_db, q, k)
    idx, _ = index.search(tied_db[90], 4)
    assert idx.tolist() == [3, 17, 90, 150]  # ties: lowest index first


@pytest.mark.parametrize("k", [1, 3, 200, 250])
def test_exact_batch_matches_brute_force(tied_db: np.ndarray, rng: np.random.Generator, k: int) -> None:
    queries = np.vstack([rng.standard_normal((6, 48)), tied_db[[90, 60]]])
    idx, dist = ExactIndex(tied_db).search(queries, k)
    assert idx.shape == dist.shape == (8, min(k, 200))
    assert_same((idx, dist), tied_db, queries, k)


def test_distances_are_plain_euclidean() -> None:
    db = np.array([[0.0, 0.0], [3.0, 4.0]], dtype=np.float32)
    idx, dist = ExactIndex(db).search(np.zeros(2, np.float32), 2)
    assert idx.tolist() == [0, 1]
    assert dist.tolist() == [0.0, 5.0]  # not 25: distances are not squared


@pytest.mark.parametrize("scan", ["numpy", "torch"])
def test_near_ties_at_float32_resolution(rng: np.random.Generator, scan: str) -> None:
    """Rows whose distances differ by less than float32 rounding of the BLAS pass still come out exact."""
    base = rng.standard_normal(256)
    db = np.repeat(base[None, :], 50, axis=0)
    db += rng.standard_normal((50, 256)) * 1e-6
    db = db.astype(np.float32)
    q = (base + 1e-3).astype(np.float32)
    for k in (1, 5, 17):
        assert_same(ExactIndex(db, scan=scan).search(q, k), db, q, k)


def test_wide_single_query_is_exact_and_reranks_only_the_rows_near_the_kth(rng: np.random.Generator,
                                                                        monkeypatch: pytest.MonkeyPatch,
                                                                        rerank: str) -> None:
    """At d = 20,480, exact (ties and near ties included, float32 and float64 queries, 1 and all BLAS threads,
    numpy's and torch's scans), re-ranking few rows. numpy's re-rank: the scan sums float32 partial dot
    products of 2048 columns in float64, an error bound 10x tighter than one float32 sum's, which leaves about
    k rows (16 on average before). The compiled one scans with one float32 sum and stops re-ranking, in
    increasing approximate distance, once the bound excludes the next row: about k + 4 rows here, at a fifth
    of numpy's cost per row."""
    import baselines.retrieval as R

    d = 20_480
    db = rng.standard_normal((111, d)).astype(np.float32)
    db /= np.linalg.norm(db, axis=1, keepdims=True)
    db[[40, 7]] = db[23]  # exact ties
    db[80] = db[81] + np.float32(1e-6)  # a near tie
    queries = db[rng.integers(0, 111, 24)] + 0.05 * rng.standard_normal((24, d)).astype(np.float32)
    queries /= np.linalg.norm(queries, axis=1, keepdims=True)
    reranked: list[int] = []
    original = R.ExactIndex._rerank
    monkeypatch.setattr(R.ExactIndex, "_rerank", lambda self, q, cand, k: (reranked.append(len(cand)),
                                                                           original(self, q, cand, k))[1])
    compiled: list[int] = []
    limit = 8 if rerank == "numpy" else 12
    for threads in ("one", "all"):
        index = ExactIndex(db, blas_threads=threads)
        if rerank == "compiled":
            _count_compiled_reranks(index, compiled)
        for q in [*queries, db[23], db[81]]:
            assert_same(index.search(q, 5), db, q, 5)
            assert_same(index.search(q.astype(np.float64), 5), db, q, 5)
    assert np.mean(reranked if rerank == "numpy" else compiled) < limit
    assert not (compiled if rerank == "numpy" else reranked)  # each path alone
    # torch's scan is one float32 sum (bound gamma_20480); numpy's re-rank narrows its many candidates by the
    # same partial sums over their rows only (ExactIndex._tighten), so the re-rank stays as small and as exact
    reranked.clear()
    compiled.clear()
    index = ExactIndex(db, scan="torch")
    if rerank == "compiled":
        _count_compiled_reranks(index, compiled)
    for q in [*queries, db[23], db[81]]:
        assert_same(index.search(q, 5), db, q, 5)
        assert_same(index.search(q.astype(np.float64), 5), db, q, 5)
    assert np.mean(reranked if rerank == "numpy" else compiled) < limit


def test_the_torch_scan_keeps_the_candidates_of_a_crowded_database_exact(rng: np.random.Generator,
                                                                       monkeypatch: pytest.MonkeyPatch,
                                                                       rerank: str) -> None:
    """200 unit rows close together at d = 20,480: the loose bound of one long float32 sum (torch's scan) takes
    nearly all of them; numpy's re-rank narrows them to a few dozen by a tighter pass first (the compiled one
    re-ranks what its bound cannot exclude, at a fifth of the cost per row), and the answer is still the
    brute-force one."""
    import baselines.retrieval as R

    d = 20_480
    base = rng.standard_normal(d)
    base /= np.linalg.norm(base)
    db = base[None, :] + rng.standard_normal((200, d)) * 3e-3
    db /= np.linalg.norm(db, axis=1, keepdims=True)
    db = db.astype(np.float32)
    db[[10, 150]] = db[120]
    reranked: list[int] = []
    original = R.ExactIndex._rerank
    monkeypatch.setattr(R.ExactIndex, "_rerank", lambda self, q, cand, k: (reranked.append(len(cand)),
                                                                           original(self, q, cand, k))[1])
    index = ExactIndex(db, scan="torch")
    for q in (db[120], base.astype(np.float32), db[5]):
        for k in (1, 5):
            assert_same(index.search(q, k), db, q, k)
    if rerank == "numpy":
        assert max(reranked) < 60  # of 200 (the loose bound alone took 179-200 of them)


def test_a_torch_scan_over_a_read_only_memmap_is_exact_and_silent(tmp_path, rng: np.random.Generator) -> None:
    db = rng.standard_normal((64, 96)).astype(np.float32)
    np.save(tmp_path / "db.npy", db)
    mm = np.load(tmp_path / "db.npy", mmap_mode="r")
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        index = ExactIndex(mm, scan="torch")
        q = np.asarray(mm[3])  # a read-only query too
        assert_same(index.search(q, 4), db, q, 4)
    with pytest.raises(RetrievalInputError, match="scan must be 'numpy' or 'torch'"):
        ExactIndex(db, scan="cuda")


@pytest.mark.parametrize("dtype", [np.float64, np.float16, np.int16])
def test_other_dtypes_and_chunked_search_are_exact(rng: np.random.Generator, dtype: type) -> None:
    db = (rng.standard_normal((300, 40)) * (30 if dtype is np.int16 else 1)).astype(dtype)
    queries = rng.standard_normal((5, 40))
    for chunk_rows in (None, 1, 7, 300, 1000):
        index = ExactIndex(db, chunk_rows=chunk_rows)
        assert_same(index.search(queries, 6), db, queries, 6)
        assert_same(index.search(queries[0], 6), db, queries[0], 6)


def test_memmap_chunked_equals_in_memory(tmp_path, rng: np.random.Generator) -> None:
    db = rng.standard_normal((500, 64)).astype(np.float16)
    db[[10, 400]] = db[250]
    path = save_descriptors(tmp_path / "db.npy", db)
    mm = load_descriptors(path)
    assert isinstance(mm, np.memmap) and mm.dtype == np.float16
    queries = np.vstack([rng.standard_normal((4, 64)), db[[250]].astype(np.float64)])
    in_memory = ExactIndex(np.asarray(db, dtype=np.float32)).search(queries, 10)
    chunked = ExactIndex(mm, chunk_rows=64).search(queries, 10)
    np.testing.assert_array_equal(chunked[0], in_memory[0])
    np.testing.assert_array_equal(chunked[1], in_memory[1])
    assert chunked[0][-1][:3].tolist() == [10, 250, 400]
    assert_same(chunked, db, queries, 10)


def test_float32_memmap_uses_the_file_without_copy(tmp_path, rng: np.random.Generator) -> None:
    db = rng.standard_normal((120, 16)).astype(np.float32)
    mm = load_descriptors(save_descriptors(tmp_path / "d.npy", db))
    index = ExactIndex(mm)
    assert index.descriptors is mm
    assert_same(index.search(db[5], 3), db, db[5], 3)


@pytest.mark.parametrize("storage", [s for s in STORAGES if s != "float32"])
def test_compressed_first_pass_is_exact_when_candidates_cover_the_database(
    tied_db: np.ndarray, rng: np.random.Generator, storage: str
) -> None:
    queries = np.vstack([rng.standard_normal((3, 48)), tied_db[[90]]])
    for candidates in (200, 500):
        index = ExactIndex(tied_db, storage, candidates=candidates, pq_m=8)
        assert_same(index.search(queries, 5), tied_db, queries, 5)
        assert_same(index.search(queries[3], 4), tied_db, queries[3], 4)


@pytest.mark.parametrize("storage", [s for s in STORAGES if s != "float32"])
def test_compressed_first_pass_reranks_exactly(rng: np.random.Generator, storage: str) -> None:
    """With fewer candidates the result may differ from exact search, but its distances are exact and sorted,
    and on well-separated clusters the top-k is found."""
    centres = rng.standard_normal((20, 64)) * 5
    db = (np.repeat(centres, 30, axis=0) + rng.standard_normal((600, 64)) * 0.1).astype(np.float32)
    index = ExactIndex(db, storage, candidates=60, pq_m=8, prefix_dim=16)
    queries = centres[[0, 7, 19]] + rng.standard_normal((3, 64)) * 0.1
    idx, dist = index.search(queries, 5)
    exact_idx, _ = ExactIndex(db).search(queries, 5)
    assert top_k_agreement(idx, exact_idx) == 1.0
    for r in range(3):
        ref = np.sqrt(((db[idx[r]].astype(np.float64) - queries[r]) ** 2).sum(axis=1))
        np.testing.assert_allclose(dist[r], ref, rtol=1e-12)
        assert np.all(np.diff(dist[r]) >= 0)


def test_compressed_first_pass_on_memmap(tmp_path, rng: np.random.Generator) -> None:
    db = rng.standard_normal((300, 32)).astype(np.float16)
    mm = load_descriptors(save_descriptors(tmp_path / "d.npy", db))
    q = rng.standard_normal(32)
    assert_same(ExactIndex(mm, "binary", candidates=300).search(q, 7), db, q, 7)


def test_approximate_index_follows_conventions(rng: np.random.Generator) -> None:
    db = rng.standard_normal((400, 16)).astype(np.float32)
    q = rng.standard_normal((3, 16)).astype(np.float32)
    approx = ApproximateIndex(db, "IVF4,Flat", nprobe=4)  # all lists probed: exact up to float32 rounding
    idx, dist = approx.search(q, 5)
    exact_idx, exact_dist = ExactIndex(db).search(q, 5)
    np.testing.assert_array_equal(idx, exact_idx)
    np.testing.assert_allclose(dist, exact_dist, rtol=1e-4)
    single_idx, _ = approx.search(q[0], 500)
    assert single_idx.shape == (400,)
    hnsw = ApproximateIndex(db, "HNSW16,Flat", ef_search=64)
    assert top_k_agreement(hnsw.search(q, 1)[0], exact_idx[:, :1]) >= 2 / 3
    with pytest.raises(RetrievalInputError, match="factory"):
        ApproximateIndex(db, "NotAnIndex")


def test_write_descriptors_streams_batches_atomically(tmp_path, rng: np.random.Generator) -> None:
    rows = rng.standard_normal((10, 4)).astype(np.float32)
    path = write_descriptors(tmp_path / "sub" / "c.npy", 10, 4, [rows[:3], rows[3:]], dtype="float16")
    np.testing.assert_array_equal(load_descriptors(path, mmap=False), rows.astype(np.float16))
    with pytest.raises(RetrievalInputError, match="expected 11"):
        write_descriptors(tmp_path / "bad.npy", 11, 4, [rows])
    with pytest.raises(RetrievalInputError, match=r"expected \(rows, 4\)"):
        write_descriptors(tmp_path / "bad.npy", 10, 4, [rows[:, :3]])
    assert not (tmp_path / "bad.npy").exists()
    assert not list(tmp_path.glob("*.tmp"))


def test_load_descriptors_errors(tmp_path) -> None:
    with pytest.raises(DatasetNotFoundError, match=r"missing\.npy"):
        load_descriptors(tmp_path / "missing.npy")
    np.save(tmp_path / "one_d.npy", np.zeros(5))
    with pytest.raises(RetrievalInputError, match="2-D"):
        load_descriptors(tmp_path / "one_d.npy")


@pytest.mark.parametrize(
    ("descriptors", "match"),
    [
        (np.zeros(5, np.float32), "2-D"),
        (np.zeros((0, 4), np.float32), "at least one row"),
        (np.array([["a", "b"]]), "numeric"),
        (np.array([[1.0, np.nan], [0.0, 0.0]], np.float32), "row 0 holds NaN"),
        (np.array([[1.0, 0.0], [np.inf, 0.0]], np.float32), "row 1 holds NaN or inf"),
    ],
)
def test_bad_descriptors(descriptors: np.ndarray, match: str) -> None:
    with pytest.raises(RetrievalInputError, match=match):
        ExactIndex(descriptors)


def test_bad_queries_and_parameters(tied_db: np.ndarray) -> None:
    index = ExactIndex(tied_db)
    q = tied_db[0]
    for k in (0, -1, 2.5, True, "3"):
        with pytest.raises(RetrievalInputError, match="k must"):
            index.search(q, k)  # type: ignore[arg-type]
    with pytest.raises(RetrievalInputError, match="dimension 47, the database has dimension 48"):
        index.search(q[:47], 1)
    with pytest.raises(RetrievalInputError, match="dimension 49"):
        index.search(np.zeros((2, 49)), 1)
    with pytest.raises(RetrievalInputError, match="1-D"):
        index.search(np.zeros((1, 1, 48)), 1)
    bad = q.astype(np.float64).copy()
    bad[3] = np.nan
    with pytest.raises(RetrievalInputError, match="NaN"):
        index.search(bad, 1)
    with pytest.raises(RetrievalInputError, match="row 1 holds NaN"):
        index.search(np.vstack([q, bad]), 1)
    huge = q.astype(np.float64) * 1e39  # finite in float64, beyond float32 (the first passes' precision)
    for storage in ("float32", "pq"):
        with pytest.raises(RetrievalInputError, match="beyond float32's range"):
            ExactIndex(tied_db, storage, candidates=50, pq_m=8).search(huge, 5)
    with pytest.raises(RetrievalInputError, match="numeric"):
        index.search(np.array(["x"] * 48), 1)
    with pytest.raises(RetrievalInputError, match="unknown storage 'int4'"):
        ExactIndex(tied_db, "int4")
    with pytest.raises(RetrievalInputError, match="pq_m=7 must divide"):
        ExactIndex(tied_db, "pq", pq_m=7)
    with pytest.raises(RetrievalInputError, match="prefix_dim"):
        ExactIndex(tied_db, "prefix", prefix_dim=100)
    with pytest.raises(RetrievalInputError, match="chunk_rows"):
        ExactIndex(tied_db, chunk_rows=0)
    assert issubclass(RetrievalInputError, PlacebenchError) and issubclass(RetrievalInputError, ValueError)


def test_blas_threads_choices_give_the_same_exact_answer(
    monkeypatch, tied_db: np.ndarray, rng: np.random.Generator
) -> None:
    import baselines.index.exact as retrieval
    import baselines.index.kernels as kernels

    monkeypatch.setattr(kernels, "_SINGLE_THREAD_ELEMENTS", 48 * 9)  # the one-thread scan in 9-row blocks
    queries = np.vstack([rng.standard_normal((4, 48)), tied_db[[90]]])
    results = []
    for blas_threads in ("auto", "all", "one"):
        index = ExactIndex(tied_db, blas_threads=blas_threads)
        for q in queries:
            results.append(index.search(q, 5))
            assert_same(results[-1], tied_db, q, 5)
    assert ExactIndex(tied_db, blas_threads="one")._one_blas_thread()
    assert not ExactIndex(tied_db, blas_threads="all")._one_blas_thread()
    monkeypatch.setattr(retrieval, "cpu_count", lambda: 2)
    monkeypatch.setattr(retrieval, "spare_cores", lambda: 1.0)
    assert ExactIndex(tied_db)._one_blas_thread()  # auto: another process holds a core
    monkeypatch.setattr(retrieval, "_ONE_THREAD_MAX_BYTES", tied_db.nbytes - 1)
    assert not ExactIndex(tied_db)._one_blas_thread()  # ... but a database too large to gain from one thread
    monkeypatch.setattr(retrieval, "_ONE_THREAD_MAX_BYTES", tied_db.nbytes)
    monkeypatch.setattr(retrieval, "spare_cores", lambda: 1.8)  # this process's own threads do not count
    assert not ExactIndex(tied_db)._one_blas_thread()
    with pytest.raises(RetrievalInputError, match="blas_threads"):
        ExactIndex(tied_db, blas_threads="two")


def test_empty_batch(tied_db: np.ndarray) -> None:
    idx, dist = ExactIndex(tied_db).search(np.zeros((0, 48), np.float32), 3)
    assert idx.shape == dist.shape == (0, 3)


def test_top_k_agreement() -> None:
    assert top_k_agreement(np.array([[1, 2], [3, 4]]), np.array([[2, 1], [3, 5]])) == 0.5
    with pytest.raises(RetrievalInputError, match="shape"):
        top_k_agreement(np.array([[1, 2]]), np.array([[1, 2, 3]]))


@pytest.mark.parametrize("storage", STORAGES)
def test_batch_rows_equal_single_queries(monkeypatch, rng: np.random.Generator, storage: str) -> None:
    """A batch (split into several query blocks, as large batches are) answers each row exactly as the same
    query searched alone; with every row re-ranked it is the brute-force answer, ties included."""
    import baselines.index.exact as retrieval
    import baselines.index.kernels as kernels

    db = rng.standard_normal((240, 32)).astype(np.float32)
    db[[5, 77, 201]] = db[120]  # ties
    queries = np.vstack([rng.standard_normal((9, 32)), db[[120]] + 1e-3, db[[120]]])
    monkeypatch.setattr(retrieval, "_BLOCK_ELEMENTS", 240 * 4)  # 4 queries per block: 3 blocks
    monkeypatch.setattr(kernels, "_SINGLE_THREAD_ELEMENTS", 32 * 7)  # re-rank/prefix products in 7-row blocks
    for candidates, blas_threads in ((30, "one"), (240, "all"), (240, "one")):
        index = ExactIndex(db, storage, candidates=candidates, pq_m=8, prefix_dim=8, blas_threads=blas_threads)
        idx, dist = index.search(queries, 6)
        for r, q in enumerate(queries):
            single = index.search(q, 6)
            np.testing.assert_array_equal(single[0], idx[r])
            np.testing.assert_array_equal(single[1], dist[r])
        if storage == "float32" or candidates >= len(db):
            assert_same((idx, dist), db, queries, 6)
            assert idx[-1][:4].tolist() == [5, 77, 120, 201]


def _reference_pq_answer(index: ExactIndex, q: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The general path's answer: the exact float64 re-rank of the first pass's ``candidates`` rows."""
    cand = index._first_pass.search(np.asarray(q, np.float32)[None, :], index.candidates)[0]
    cand = np.unique(cand[cand >= 0])
    return index._rerank(np.asarray(q, np.float64), cand, k)


def _refined(index: ExactIndex, q: np.ndarray, k: int):
    q = np.asarray(q, np.float64)
    return index._refine.search(q, float(np.sqrt(q @ q)), k, index.candidates)


def test_pq_single_query_refine_path_equals_the_exact_rerank_of_the_candidates(tied_db, rng) -> None:
    """Single PQ queries go through faiss's IndexRefine (re-rank against a float16 copy in C++) and are then made
    exact: the answer must be the float64 re-rank of the same candidates, ties (lowest index first) included."""
    index = ExactIndex(tied_db, "pq", candidates=60, pq_m=8)
    assert index._refine is not None
    queries = [tied_db[90], tied_db[61], tied_db[90] + 1e-4, *rng.standard_normal((20, 48))]
    used = 0
    for q in queries:
        for k in (1, 4, 5):
            got = index.search(q, k)
            ref = _reference_pq_answer(index, q, k)
            np.testing.assert_array_equal(got[0], ref[0])
            np.testing.assert_allclose(got[1], ref[1], rtol=0, atol=0)
            used += _refined(index, q, k) is not None
    assert used > 0  # the refine path answered (not only the fallback)
    idx, _ = index.search(tied_db[90], 4)
    assert idx.tolist() == [3, 17, 90, 150]
    index.candidates = 12  # a changed candidate count is what the next search re-ranks
    for q in queries[3:]:
        got, ref = index.search(q, 5), _reference_pq_answer(index, q, 5)
        np.testing.assert_array_equal(got[0], ref[0])


def test_pq_refine_path_falls_back_when_faiss_returned_too_few_rows(rng) -> None:
    """Many rows at the same distance: the m rows faiss returns cannot exclude the others, so the general
    re-rank answers (same result as the reference)."""
    db = np.repeat(rng.standard_normal((1, 16)).astype(np.float32), 80, axis=0)
    db[::7] += 0.5
    index = ExactIndex(db, "pq", candidates=50, pq_m=4)
    q = db[1].astype(np.float64)
    assert _refined(index, q, 3) is None
    got, ref = index.search(q, 3), _reference_pq_answer(index, q, 3)
    np.testing.assert_array_equal(got[0], ref[0])
    assert got[0].tolist() == [1, 2, 3]


def test_pq_refine_path_is_exact_below_float16_resolution(rng) -> None:
    """float16 rounding can reverse two rows' order: A = base + 0.49 step_0 e_0 rounds back to base, B = base +
    0.51 step_1 e_1 rounds up to a full step_1 = step_0 / 2. For q = base + e_0 + e_1, A is truly nearer but its
    float16 copy is farther; the answer must still be A first (this fails if the float16 rounding error e_i is
    left out of the bounds)."""
    step0, step1 = 2.0**-10, 2.0**-11  # float16 steps in [1, 2) and [0.5, 1)
    base = (rng.standard_normal(64) * 0.1).astype(np.float16).astype(np.float32)
    base[0], base[1] = 1.5, 0.75
    a, b = base.copy(), base.copy()
    a[0] += 0.49 * step0
    b[1] += 0.51 * step1
    assert np.array_equal(a.astype(np.float16), base.astype(np.float16)) and b.astype(np.float16)[1] == 0.75 + step1
    db = np.vstack([base + 0.3 * rng.standard_normal((150, 64)).astype(np.float32), a, b])
    index = ExactIndex(db, "pq", candidates=80, pq_m=16)
    q = base.astype(np.float64)
    q[:2] += 1.0
    for k in (1, 2, 5):
        got, ref = index.search(q, k), _reference_pq_answer(index, q, k)
        np.testing.assert_array_equal(got[0], ref[0])
        np.testing.assert_array_equal(got[1], ref[1])
        assert_same(got, db, q, k)
        assert _refined(index, q, k) is not None  # answered by the refine path, not the fallback
    assert index.search(q, 2)[0].tolist() == [150, 151]


def test_pq_refine_path_reranks_from_float32_when_float16_overflows(rng) -> None:
    """A database with values beyond float16's range (65504) is re-ranked from its float32 rows (error 0)."""
    db = rng.standard_normal((120, 16)).astype(np.float32) * 1e5
    index = ExactIndex(db, "pq", candidates=40, pq_m=4)
    assert index._refine is not None and index._refine._err_max == 0
    for q in (db[7], rng.standard_normal(16) * 1e5):
        got, ref = index.search(q, 4), _reference_pq_answer(index, q, 4)
        np.testing.assert_array_equal(got[0], ref[0])
    assert index.search(db[7], 1)[0].tolist() == [7]


def test_pq_refine_copy_is_skipped_for_memmaps(tmp_path, rng) -> None:
    db = rng.standard_normal((120, 16)).astype(np.float32)
    mm = load_descriptors(save_descriptors(tmp_path / "d.npy", db))
    index = ExactIndex(mm, "pq", candidates=40, pq_m=4)
    assert index._refine is None
    q = rng.standard_normal(16)
    np.testing.assert_array_equal(index.search(q, 5)[0], _reference_pq_answer(index, q, 5)[0])


def test_make_index_by_name(rng: np.random.Generator) -> None:
    """A storage name gives an ExactIndex, anything else a faiss factory string; parameters are checked
    against the class before any index is built."""
    from baselines.retrieval import check_index_spec, make_index

    db = rng.standard_normal((64, 16)).astype(np.float32)
    exact = make_index(db)
    assert isinstance(exact, ExactIndex) and exact.storage == "float32"
    pq = make_index(db, "pq", {"candidates": 64, "pq_m": 4})
    assert isinstance(pq, ExactIndex) and pq.candidates == 64
    q = rng.standard_normal(16)
    assert_same(pq.search(q, 5), db, q, 5)
    flat = make_index(db, "IVF1,Flat", {"nprobe": 1})
    assert isinstance(flat, ApproximateIndex)
    np.testing.assert_array_equal(flat.search(q, 5)[0], brute_force(db, q, 5)[0])  # one list: exhaustive
    with pytest.raises(RetrievalInputError, match=r"takes no parameter ef_serch.*ef_search"):
        check_index_spec("HNSW32,Flat", {"ef_serch": 10})
    with pytest.raises(RetrievalInputError, match="candidates"):
        check_index_spec("float32", {"cands": 3})
    with pytest.raises(RetrievalInputError, match="index must be"):
        check_index_spec(None)  # type: ignore[arg-type]
    with pytest.raises(RetrievalInputError, match="Bogus"):
        make_index(db, "Bogus,Flat")
    with pytest.raises(RetrievalInputError, match="beyond float32's range"):
        flat.search(q * 1e39, 5)


@pytest.mark.parametrize("dim", [48, 2560, 40_000])
def test_the_blocked_rerank_equals_the_gathered_reference_bit_for_bit(rng: np.random.Generator, dim: int) -> None:
    """The re-rank works a cache-sized block of rows at a time (one row at a time for wide rows); every row's
    float64 sum must stay the reference's own, or near-ties could come out in another order than brute force."""
    from baselines.index.kernels import _exact_sq_of

    db = rng.standard_normal((60, dim)).astype(np.float32)
    q = rng.standard_normal(dim)
    for rows in (np.array([7]), np.arange(0, 60, 3), np.arange(60)):
        reference = ((np.asarray(db[rows], dtype=np.float64) - q) ** 2).sum(axis=1)
        np.testing.assert_array_equal(_exact_sq_of(db, rows, q), reference)
