"""Retrieval measurements for docs/performance.md: single-query latency of faiss, numpy and ExactIndex, the
compressed first passes (agreement with exact search and latency against the number of re-ranked
candidates) and approximate faiss indexes (recall against exact search).

Timing is *interleaved*: every query is answered by every method in turn, repeated, and the median per
method is reported with its ratio to numpy's mat-vec measured in the same loop, because the machines these
run on are shared and noisy (ratios within one run are meaningful, absolute times only with the machine).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Mapping

import numpy as np

from baselines.retrieval import ApproximateIndex, ExactIndex, faiss_threads, top_k_agreement

from .descriptors import DescriptorSet

#: Untimed pause after every timed call (seconds): OpenMP runtimes (faiss, torch) keep their idle threads
#: spinning for a while after a parallel region, which takes the cores from the *next* method's OpenBLAS
#: worker threads (measured: numpy's mat-vec right after torch's ``mv`` took twice as long as ExactIndex's
#: own mat-vec a few calls later). Pausing after every call starts each method from a quiet machine state.
SETTLE_S = 0.003


def interleaved_times(
    funcs: Mapping[str, Callable[[np.ndarray], object]], queries: np.ndarray, repeat: int = 3
) -> dict[str, tuple[float, float]]:
    """(median wall seconds, median CPU seconds of this process) per call of each function, calls interleaved
    query by query (one warm-up round), with an untimed ``SETTLE_S`` pause after each call. CPU time counts
    every thread of the process, so a method whose threads spin (OpenMP) shows CPU time above its wall time;
    on a loaded machine wall time includes waiting for a core and CPU time does not."""
    for f in funcs.values():
        f(queries[0])
    wall: dict[str, list[float]] = {name: [] for name in funcs}
    cpu: dict[str, list[float]] = {name: [] for name in funcs}
    for _ in range(repeat):
        for q in queries:
            for name, f in funcs.items():
                c0 = time.process_time()
                t0 = time.perf_counter()
                f(q)
                wall[name].append(time.perf_counter() - t0)
                cpu[name].append(time.process_time() - c0)
                time.sleep(SETTLE_S)
    return {name: (float(np.median(wall[name])), float(np.median(cpu[name]))) for name in funcs}


def back_to_back_ms(
    funcs: Mapping[str, Callable[[np.ndarray], object]], queries: np.ndarray, repeat: int = 3
) -> dict[str, float]:
    """Mean wall milliseconds per call of each function over ``queries`` answered one after another (a stream
    of single queries, as a localizer issues them at full rate: warm caches, no pause), best of ``repeat``
    passes; the functions take turns pass by pass, so the machine's state drifts for all of them alike."""
    best = {name: float("inf") for name in funcs}
    for f in funcs.values():
        f(queries[0])
    for _ in range(repeat):
        for name, f in funcs.items():
            t0 = time.perf_counter()
            for q in queries:
                f(q)
            best[name] = min(best[name], (time.perf_counter() - t0) / len(queries))
            time.sleep(0.01)
    return {name: t * 1e3 for name, t in best.items()}


def interleaved_median(
    funcs: Mapping[str, Callable[[np.ndarray], object]], queries: np.ndarray, repeat: int = 3
) -> dict[str, float]:
    """Median wall seconds per call of each function (see :func:`interleaved_times`)."""
    return {name: t[0] for name, t in interleaved_times(funcs, queries, repeat).items()}


def openblas_one_thread() -> Callable[[], contextlib.AbstractContextManager] | None:
    """A context-manager factory running numpy's OpenBLAS on one thread (via its ``*_set_num_threads``
    symbol, found with ctypes in numpy's bundled library); None where that library is not found."""
    import ctypes
    import glob
    import os

    libs = glob.glob(os.path.join(os.path.dirname(np.__file__), os.pardir, "numpy.libs", "*openblas*"))
    for path in libs:
        lib = ctypes.CDLL(path)
        for prefix in ("scipy_openblas", "openblas"):
            for suffix in ("64_", ""):
                setter = getattr(lib, f"{prefix}_set_num_threads{suffix}", None)
                getter = getattr(lib, f"{prefix}_get_num_threads{suffix}", None)
                if setter is not None and getter is not None:

                    @contextlib.contextmanager
                    def one(setter=setter, getter=getter):
                        old = getter()
                        setter(1)
                        try:
                            yield
                        finally:
                            setter(old)

                    return one
    return None


def single_query_methods(
    database: np.ndarray, k: int = 5, *, diagnostics: bool = True
) -> dict[str, Callable[[np.ndarray], object]]:
    """The single-query contenders: faiss defaults and variants, numpy, torch and the project's ExactIndex.

    ``diagnostics`` adds the variants that explain faiss's single-query time: one OpenMP thread, and BLAS
    forced (``faiss.cvar.distance_compute_blas_threshold = 1``: an sgemm with one query row).
    """
    import faiss

    flat = faiss.IndexFlatL2(database.shape[1])
    flat.add(database)
    sqnorms = np.einsum("ij,ij->i", database, database)
    index = ExactIndex(database)

    def faiss_default(q: np.ndarray) -> object:
        return flat.search(q[None, :], k)

    def faiss_one_thread(q: np.ndarray) -> object:
        with faiss_threads(1):
            return flat.search(q[None, :], k)

    def faiss_blas(q: np.ndarray) -> object:
        old = faiss.cvar.distance_compute_blas_threshold
        faiss.cvar.distance_compute_blas_threshold = 1
        try:
            return flat.search(q[None, :], k)
        finally:
            faiss.cvar.distance_compute_blas_threshold = old

    def numpy_matvec(q: np.ndarray) -> object:
        return database @ q

    def numpy_topk(q: np.ndarray) -> object:
        a = sqnorms - 2.0 * (database @ q)
        return np.argpartition(a, k - 1)[:k]

    def exact_index(q: np.ndarray) -> object:
        return index.search(q, k)

    methods: dict[str, Callable[[np.ndarray], object]] = {"faiss IndexFlatL2 (default)": faiss_default}
    if diagnostics:
        import torch

        tdb = torch.from_numpy(database)

        def torch_mv(q: np.ndarray) -> object:
            return torch.mv(tdb, torch.from_numpy(q))

        methods["faiss IndexFlatL2 (1 thread)"] = faiss_one_thread
        methods["faiss IndexFlatL2 (BLAS forced)"] = faiss_blas
        methods["torch mv"] = torch_mv
    methods["numpy mat-vec"] = numpy_matvec
    if diagnostics:
        one = openblas_one_thread()
        if one is not None:

            def numpy_one_thread(q: np.ndarray) -> object:
                with one():
                    return database @ q

            methods["numpy mat-vec (1 OpenBLAS thread)"] = numpy_one_thread
        methods["numpy mat-vec + argpartition"] = numpy_topk
    methods["ExactIndex float32"] = exact_index
    if diagnostics:
        for mode in ("all", "one"):
            forced = ExactIndex(database, blas_threads=mode)
            methods[f"ExactIndex float32 (blas_threads={mode})"] = lambda q, ix=forced: ix.search(q, k)
    return methods


def single_query_table(database: np.ndarray, queries: np.ndarray, k: int = 5, repeat: int = 3) -> list[dict]:
    """Rows {method, ms, cpu_ms, vs_numpy, cpu_vs_numpy} for one database (ratios to numpy's mat-vec measured
    in the same interleaved loop)."""
    med = interleaved_times(single_query_methods(database, k), queries, repeat)
    wall0, cpu0 = med["numpy mat-vec"]
    return [
        {"method": m, "ms": w * 1e3, "cpu_ms": c * 1e3, "vs_numpy": w / wall0, "cpu_vs_numpy": c / max(cpu0, 1e-9)}
        for m, (w, c) in med.items()
    ]


_OMP_CHILD = """
import json, sys, numpy as np
from benchmarks.retrieval_study import interleaved_times, single_query_methods
n, dim, m = (int(a) for a in sys.argv[1:4])
rng = np.random.default_rng(7)
db = rng.standard_normal((n, dim), dtype=np.float32)
q = rng.standard_normal((m, dim), dtype=np.float32)
methods = single_query_methods(db, diagnostics=False)
keep = ("faiss IndexFlatL2 (default)", "numpy mat-vec")
med = interleaved_times({k: methods[k] for k in keep}, q, 2)
print(json.dumps({k: [w * 1e3, c * 1e3] for k, (w, c) in med.items()}))
"""


def faiss_wait_policy(n: int = 10_000, dim: int = 2560, queries: int = 30) -> list[dict]:
    """faiss's default single query in child processes with OpenMP's wait policy left as is and set to
    ``OMP_WAIT_POLICY=PASSIVE`` (idle OpenMP threads sleep instead of spinning; it must be set before the
    OpenMP runtime loads, hence the child processes), each with its own numpy mat-vec as the yardstick."""
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    rows = []
    for label, policy in (("unset (libgomp default)", None), ("PASSIVE", "PASSIVE")):
        env = dict(os.environ)
        env.pop("OMP_WAIT_POLICY", None)
        if policy:
            env["OMP_WAIT_POLICY"] = policy
        out = subprocess.run(
            [sys.executable, "-c", _OMP_CHILD, str(n), str(dim), str(queries)],
            cwd=root,
            env=env,
            capture_output=True,
            text=True,
            check=True,
        )
        med = json.loads(out.stdout.strip().splitlines()[-1])
        (fw, fc), (nw, nc) = med["faiss IndexFlatL2 (default)"], med["numpy mat-vec"]
        rows.append(
            {
                "policy": label,
                "faiss_ms": fw,
                "faiss_cpu_ms": fc,
                "numpy_ms": nw,
                "numpy_cpu_ms": nc,
                "faiss_vs_numpy": fw / nw,
            }
        )
    return rows


def faiss_batch_ms(database: np.ndarray, queries: np.ndarray, k: int = 5) -> float:
    """faiss IndexFlatL2 per-query time when all queries are searched as one batch (the paper's regime)."""
    import faiss

    flat = faiss.IndexFlatL2(database.shape[1])
    flat.add(database)
    flat.search(queries[:2], k)
    t0 = time.perf_counter()
    flat.search(queries, k)
    return (time.perf_counter() - t0) / len(queries) * 1e3


#: Compressed first passes measured on the page: (label, storage, constructor kwargs).
COMPRESSED_CONFIGS: tuple[tuple[str, str, dict], ...] = (
    ("pq 1280x4fs", "pq", {"pq_m": 1280}),
    ("pq 640x4fs", "pq", {"pq_m": 640}),
    ("pq 320x4fs", "pq", {"pq_m": 320}),
    ("prefix 320 float32", "prefix", {"prefix_dim": 320}),
    ("binary 2560 bits", "binary", {}),
    ("int8 (faiss SQ8)", "int8", {}),
    ("float16 (faiss SQfp16)", "float16", {}),
)


def compressed_sweep(
    ds: DescriptorSet,
    candidates: tuple[int, ...] = (25, 50, 100, 150, 200, 400, 800),
    configs: tuple[tuple[str, str, dict], ...] = COMPRESSED_CONFIGS,
    k: int = 5,
    timed_queries: int = 40,
    repeat: int = 2,
    progress: Callable[[str], None] = print,
) -> list[dict]:
    """Rows {config, candidates, agreement (top-k set equals exact), ms, vs_numpy, build_s} for each config."""
    db, queries = ds.database, ds.queries
    exact = ExactIndex(db)
    exact_idx, _ = exact.search(queries, k)
    rows: list[dict] = []
    timed = queries[:timed_queries]
    for label, storage, kwargs in configs:
        t0 = time.perf_counter()
        index = ExactIndex(db, storage, candidates=max(candidates), **kwargs)
        build_s = time.perf_counter() - t0
        funcs: dict[str, Callable[[np.ndarray], object]] = {"numpy mat-vec": lambda q: db @ q}
        agreement = {}
        for c in candidates:
            index_c = _with_candidates(index, c)
            idx, _ = index_c.search(queries, k)
            agreement[c] = top_k_agreement(idx, exact_idx)
            funcs[str(c)] = lambda q, ix=index_c: ix.search(q, k)
        times = interleaved_times(funcs, timed, repeat)
        med = {name: t[0] for name, t in times.items()}
        for c in candidates:
            rows.append(
                {
                    "config": label,
                    "candidates": c,
                    "agreement": agreement[c],
                    "ms": med[str(c)] * 1e3,
                    "cpu_ms": times[str(c)][1] * 1e3,
                    "numpy_ms": med["numpy mat-vec"] * 1e3,
                    "vs_numpy": med[str(c)] / med["numpy mat-vec"],
                    "build_s": build_s,
                }
            )
        progress(
            f"  {label}: built in {build_s:.1f} s; "
            + ", ".join(f"{c}: {agreement[c]:.3f} @ {med[str(c)] * 1e3:.2f} ms" for c in candidates)
        )
    return rows


def _with_candidates(index: ExactIndex, candidates: int) -> ExactIndex:
    """A shallow copy of a built index with another candidate count (the first pass is shared)."""
    clone = object.__new__(ExactIndex)
    clone.__dict__.update(index.__dict__)
    clone.candidates = candidates
    return clone


#: Approximate faiss indexes measured on the page: (factory string, search parameters).
APPROXIMATE_CONFIGS: tuple[tuple[str, dict], ...] = (
    ("IVF100,Flat", {"nprobe": 1}),
    ("IVF100,Flat", {"nprobe": 8}),
    ("IVF100,Flat", {"nprobe": 32}),
    ("IVF100,PQ640x4fs", {"nprobe": 8}),
    ("IVF100,PQ640x4fs", {"nprobe": 32}),
    ("HNSW32,Flat", {"ef_search": 64}),
    ("HNSW32,Flat", {"ef_search": 256}),
)


def approximate_sweep(
    ds: DescriptorSet,
    configs: tuple[tuple[str, dict], ...] = APPROXIMATE_CONFIGS,
    k: int = 5,
    timed_queries: int = 40,
    repeat: int = 2,
    progress: Callable[[str], None] = print,
) -> list[dict]:
    """Rows {factory, params, recall@1, top-k agreement, ms, vs_numpy, build_s} for each approximate index."""
    db, queries = ds.database, ds.queries
    exact_idx, _ = ExactIndex(db).search(queries, k)
    built: dict[str, tuple[ApproximateIndex, float]] = {}
    rows = []
    for factory, params in configs:
        if factory not in built:  # one build per factory string, shared by its search settings
            t0 = time.perf_counter()
            built[factory] = (ApproximateIndex(db, factory), time.perf_counter() - t0)
        index, build_s = built[factory]
        _apply_params(index, params)
        idx, _ = index.search(queries, k)
        times = interleaved_times(
            {"numpy mat-vec": lambda q: db @ q, "index": lambda q, ix=index: ix.search(q, k)},
            queries[:timed_queries],
            repeat,
        )
        med = {name: t[0] for name, t in times.items()}
        row = {
            "factory": factory,
            "params": ", ".join(f"{key}={v}" for key, v in params.items()),
            "recall_at_1": float(np.mean(idx[:, 0] == exact_idx[:, 0])),
            "agreement": top_k_agreement(idx, exact_idx),
            "recall_at_k": float(np.mean([len(set(a) & set(e)) / k for a, e in zip(idx, exact_idx)])),
            "ms": med["index"] * 1e3,
            "cpu_ms": times["index"][1] * 1e3,
            "vs_numpy": med["index"] / med["numpy mat-vec"],
            "build_s": build_s,
        }
        rows.append(row)
        progress(
            f"  {factory} {row['params']}: R@1 {row['recall_at_1']:.3f}, top-{k} {row['agreement']:.3f}, "
            f"{row['ms']:.2f} ms"
        )
    return rows


def _apply_params(index: ApproximateIndex, params: dict) -> None:
    import faiss

    if "nprobe" in params:
        faiss.extract_index_ivf(index.index).nprobe = int(params["nprobe"])
    if "ef_search" in params:
        index.index.hnsw.efSearch = int(params["ef_search"])
