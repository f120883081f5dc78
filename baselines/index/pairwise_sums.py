"""Exact float64 squared distances, compiled (numba), equal bit for bit to numpy's
``((db[rows] - q) ** 2).sum(axis=1)`` and 3-5x faster; and the whole single-query selection after the scan in
one compiled call.

**Why it is exact.** numpy sums a contiguous float64 row *pairwise* (its ``pairwise_sum``, which every
float64 ``add.reduce`` over a contiguous axis uses): a block of ``n <= 128`` numbers is summed in 8
interleaved accumulators (``r_j = x_j + x_{j+8} + x_{j+16} + ...``, left to right), which are combined as
``((r_0 + r_1) + (r_2 + r_3)) + ((r_4 + r_5) + (r_6 + r_7))``, and the last ``n mod 8`` numbers are then
added one by one; a block of ``n < 8`` is summed left to right from 0; a longer block is split at
``n_2 = floor(n / 2)`` rounded down to a multiple of 8, and the two halves' sums are added.
:func:`summation_plan` writes that tree down once per dimension (its leaves, and the order in which their sums
are added), and the kernel follows it. The 8 accumulators are independent of each other, so they are exactly
two 4-wide float64 vectors: :func:`_lanes` adds them with vector instructions. It is written in LLVM IR
because numba's own vectorizer leaves them scalar (measured: 3x slower). IEEE-754 subtraction, multiplication
and addition are correctly rounded, and nothing is reassociated or fused (no fast-math flags, no FMA
contraction), so the result does not depend on the CPU or its vector width; :func:`checked` confirms it on
the running machine, against numpy itself, before any search uses the kernels.

**Why it is fast.** numpy makes four passes over a float64 copy of every row (convert, subtract, square,
sum, the sum with scalar adds); the kernel makes one over the float32 row. Measured on the 2-core machine,
per row (``benchmarks/test_retrieval_speed.py`` has the index-level figures): 2,560 dimensions 0.5 us
against 4.5 us, 20,480 dimensions 4.8 us against 22 us.

Needs numba (the ``torch`` and ``classics`` extras bring it). Without it, or when the check fails,
:func:`baselines.index.kernels.compiled_sums` is None and the index sums with numpy
(:func:`baselines.index.kernels._exact_sq_of`): the same answers, slower.
"""

from __future__ import annotations

import functools
import warnings
from types import SimpleNamespace
from typing import Any

import numpy as np
from llvmlite import ir
from numba import njit, types
from numba.core import cgutils
from numba.extending import intrinsic

__all__ = ["TOP_K_MAX", "checked", "exact_rows", "summation_plan", "top_k"]

#: numpy's pairwise block: at most this many numbers are summed in the 8 accumulators
_BLOCK = 128
#: the combination program's marker for "add the two sums on top of the stack"
_ADD = -1


@functools.lru_cache(maxsize=64)
def summation_plan(n: int) -> tuple[np.ndarray, np.ndarray, int]:
    """numpy's pairwise summation tree of ``n`` contiguous numbers (module docstring):
    ``(leaves, program, levels)``.

    ``leaves``: ``(L, 2)`` int64 ``(start, length)`` of each block summed directly, left to right.
    ``program``: the tree in postfix order, one int64 per step: ``i >= 0`` pushes the sum of leaf ``i``,
    ``-1`` replaces the top two sums ``a, b`` by ``a + b``. Read-only arrays, cached per ``n``.
    ``levels``: ``h`` when the tree is perfect, ``2^h`` leaves of one length, a multiple of 8, each pair of
    neighbours added level by level (every dimension of the form ``8 m 2^h`` with ``8 m <= 128``: 320 to
    20,480, 4096, ...); the kernels then skip the program and the leaves' remainders (measured 12-18% faster
    per row). ``-1`` otherwise."""
    if n < 1:
        raise ValueError(f"summation_plan needs n >= 1, got {n}")
    leaves: list[tuple[int, int]] = []
    program: list[int] = []
    pending = [(0, n, False)]  # (start, length, halves done): an explicit stack, not recursion
    while pending:
        start, length, done = pending.pop()
        if done:
            program.append(_ADD)
        elif length <= _BLOCK:
            program.append(len(leaves))
            leaves.append((start, length))
        else:
            half = length // 2
            half -= half % 8
            pending += [(start, length, True), (start + half, length - half, False), (start, half, False)]
    arrays = np.array(leaves, dtype=np.int64), np.array(program, dtype=np.int64)
    for a in arrays:
        a.flags.writeable = False
    return (*arrays, _perfect_levels(leaves, program))


def _perfect_levels(leaves: list[tuple[int, int]], program: list[int]) -> int:
    """``h`` when ``leaves`` and ``program`` are a perfect tree of ``2^h`` equal leaves whose length is a multiple
    of 8 (:func:`summation_plan`), else -1."""
    count, length = len(leaves), leaves[0][1]
    h = count.bit_length() - 1
    if count != 1 << h or length % 8 or any(n != length for _, n in leaves):
        return -1
    perfect = [0]
    for level in range(h):  # the postfix program of a perfect tree, one level deeper at a time
        width = 1 << level
        perfect = [*perfect, *(i + width if i >= 0 else i for i in perfect), _ADD]
    return h if perfect == program else -1


_F64X4 = ir.VectorType(ir.DoubleType(), 4)
_F32X4 = ir.VectorType(ir.FloatType(), 4)


def _array(dtype: Any, ndim: int) -> Any:
    """numba's type of a read-only C-contiguous array (which writable ones convert to, so that one compiled
    variant serves both: each variant costs seconds to compile the first time)."""
    return types.Array(dtype, ndim, "C", readonly=True)


_DB, _ROWS, _SUMS = _array(types.float32, 2), _array(types.int64, 1), _array(types.float64, 1)
_LEAVES, _PROGRAM, _DOTS = _array(types.int64, 2), _array(types.int64, 1), _array(types.float32, 1)
#: the query types the kernels take: float32 (the online path's own query) and float64
_QUERIES = (_array(types.float32, 1), _array(types.float64, 1))


def _typed_row_and_query(row: Any, q: Any) -> bool:
    """Whether the kernels' vector loads are valid: a C-contiguous float32 row and a C-contiguous float64 or
    float32 query (a float32 query's numbers are converted exactly, as ``astype(float64)`` would)."""
    return (isinstance(row, types.Array) and row.dtype == types.float32 and row.layout == "C"
            and isinstance(q, types.Array) and q.dtype in (types.float32, types.float64) and q.layout == "C")


@intrinsic
def _lanes(typingctx: Any, row: Any, q: Any, start: Any, steps: Any) -> Any:
    """The 8 accumulators of the leaf at ``start``: lane j is ``sum_s (f64(row[start + 8s + j]) -
    f64(q[start + 8s + j]))^2`` for s = 0 .. steps-1, in that order, from 0 (``0 + x = x`` for a square), added as
    two <4 x double> vectors. Types other than :func:`_typed_row_and_query`'s do not compile."""
    if not _typed_row_and_query(row, q):
        return None
    q_vector = _F32X4 if q.dtype == types.float32 else _F64X4

    def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
        row_a = context.make_array(signature.args[0])(context, builder, args[0])
        q_a = context.make_array(signature.args[1])(context, builder, args[1])
        rbase, qbase = builder.gep(row_a.data, [args[2]]), builder.gep(q_a.data, [args[2]])
        zero = ir.Constant(_F64X4, [0.0] * 4)
        acc = [cgutils.alloca_once_value(builder, zero), cgutils.alloca_once_value(builder, zero)]

        def load4(base: Any, vector: Any, offset: Any) -> Any:
            value = builder.load(builder.bitcast(builder.gep(base, [offset]), vector.as_pointer()),
                                 align=vector.element.get_abi_size(context.target_data))
            return value if vector is _F64X4 else builder.fpext(value, _F64X4)

        with cgutils.for_range(builder, args[3]) as loop:
            offset = builder.mul(loop.index, ir.Constant(loop.index.type, 8))
            for half, slot in enumerate(acc):
                at = builder.add(offset, ir.Constant(loop.index.type, 4 * half))
                diff = builder.fsub(load4(rbase, _F32X4, at), load4(qbase, q_vector, at))
                builder.store(builder.fadd(builder.load(slot), builder.fmul(diff, diff)), slot)
        lanes = [builder.extract_element(builder.load(slot), ir.Constant(ir.IntType(32), j))
                 for slot in acc for j in range(4)]
        return context.make_tuple(builder, signature.return_type, lanes)

    return types.UniTuple(types.float64, 8)(row, q, types.intp, types.intp), codegen


@njit(nogil=True, inline="always")
def _combine(lanes: Any, first: int) -> float:  # pragma: no cover (compiled)
    """numpy's combination of a block's 8 accumulators ``lanes[first:first + 8]``."""
    f = first
    return (((lanes[f] + lanes[f + 1]) + (lanes[f + 2] + lanes[f + 3]))
            + ((lanes[f + 4] + lanes[f + 5]) + (lanes[f + 6] + lanes[f + 7])))


@njit(nogil=True, inline="always")
def _tail(row: Any, q: Any, total: float, start: int, stop: int) -> float:  # pragma: no cover (compiled)
    """``total`` plus the squares of ``row[start:stop] - q[start:stop]``, one by one (a block's last n mod 8)."""
    for i in range(start, stop):
        x = np.float64(row[i]) - np.float64(q[i])
        total += x * x
    return total


#: rows summed together, leaf by leaf: independent streams from memory and chains of additions in flight
#: (measured per row of 20,480 on rows out of cache: 7.0 us one at a time, 5.8 two, 5.3 four or six)
GROUP = 4


@njit(nogil=True, inline="always")
def _exact_group(db: Any, rows: Any, q: Any, leaves: Any, program: Any, levels: int, sums: Any, stack: Any,
                 out: Any) -> None:  # pragma: no cover (compiled)
    """``out[g] = float64 ((db[rows[g]] - q) ** 2).sum()`` in numpy's order for the (at most :data:`GROUP`) rows:
    every leaf of :func:`summation_plan` summed into ``sums[g]``, then the leaves' sums combined: neighbours level
    by level for a perfect tree (``levels >= 0``), else by running ``program`` on ``stack``. (Running the program
    and summing each leaf as it comes, without ``sums``, measured 1.6x slower: its branches.)"""
    if levels >= 0:
        length = leaves[0, 1]
        for leaf in range(leaves.shape[0]):
            for g in range(rows.shape[0]):
                sums[g, leaf] = _combine(_lanes(db[rows[g]], q, leaf * length, length // 8), 0)
        for g in range(rows.shape[0]):
            width = leaves.shape[0]
            for _ in range(levels):
                width //= 2
                for i in range(width):
                    sums[g, i] = sums[g, 2 * i] + sums[g, 2 * i + 1]
            out[g] = sums[g, 0]
        return
    for leaf in range(leaves.shape[0]):
        start, length = leaves[leaf, 0], leaves[leaf, 1]
        steps = length // 8
        for g in range(rows.shape[0]):
            row = db[rows[g]]
            total = _combine(_lanes(row, q, start, steps), 0) if steps > 0 else 0.0
            sums[g, leaf] = _tail(row, q, total, start + 8 * steps, start + length)
    for g in range(rows.shape[0]):
        top = 0
        for step in program:
            if step >= 0:
                stack[top] = sums[g, step]
                top += 1
            else:
                top -= 1
                stack[top - 1] = stack[top - 1] + stack[top]
        out[g] = stack[0]


@njit([(_DB, _ROWS, _QUERIES[1], _LEAVES, _PROGRAM, types.int64)], nogil=True, cache=True)
def exact_rows(db: Any, rows: Any, q: Any, leaves: Any, program: Any,
               levels: int) -> Any:  # pragma: no cover (compiled)
    """float64 ``((db[rows] - q) ** 2).sum(axis=1)`` in numpy's order (module docstring)."""
    n, dim = db.shape
    if q.shape[0] != dim:
        raise ValueError("exact_rows: the query's length is not the database's dimension")
    for r in rows:
        if r < 0 or r >= n:
            raise IndexError("exact_rows: a row index is outside the database")
    out = np.empty(rows.shape[0])
    sums, stack = np.empty((GROUP, leaves.shape[0])), np.empty(leaves.shape[0])
    for j in range(0, rows.shape[0], GROUP):
        _exact_group(db, rows[j:j + GROUP], q, leaves, program, levels, sums, stack, out[j:j + GROUP])
    return out


#: largest ``k`` that :func:`top_k` takes (it keeps sorted buffers of ``k`` entries); a larger ``k`` goes through
#: numpy's ``partition`` (whose numba version takes 8 s to compile) and :func:`exact_rows`
TOP_K_MAX = 64


@njit(nogil=True, cache=True)
def _kth_smallest(a: Any, k: int) -> float:  # pragma: no cover (compiled)
    """The ``k``-th smallest of ``a`` (finite, ``1 <= k <= len(a)``): one pass keeping the ``k`` smallest sorted."""
    best = np.empty(k)
    count = 0
    for x in a:
        if count < k:
            j = count
            count += 1
        elif x < best[k - 1]:
            j = k - 1
        else:
            continue
        while j > 0 and best[j - 1] > x:
            best[j] = best[j - 1]
            j -= 1
        best[j] = x
    return best[k - 1]


@njit(nogil=True, cache=True, fastmath={"reassoc"})
def _sq_norm(q: Any) -> float:  # pragma: no cover (compiled)
    """``q @ q`` in float64 in any order (vectorised): it only sizes the bound, whose float64 term covers any
    summation order; NaN or inf when ``q`` holds one (``reassoc`` alone assumes nothing about them)."""
    total = 0.0
    for i in range(q.shape[0]):  # indexed, not iterated: only then does it vectorise (measured 2 us, not 20)
        x = np.float64(q[i])
        total += x * x
    return total


@njit([(_DB, _DOTS, _SUMS, query, types.int64, types.UniTuple(types.float64, 3), _LEAVES, _PROGRAM, types.int64)
       for query in _QUERIES], nogil=True, cache=True)
def top_k(db: Any, dots: Any, sqnorms: Any, q: Any, k: int, tau_coefficients: Any, leaves: Any, program: Any,
          levels: int) -> Any:  # pragma: no cover (compiled)
    """The exact top ``k`` (``1 <= k <= TOP_K_MAX``, ``k < n``) of one query after its float32 scan
    ``dots = db @ q``. Returns ``(indices int64, squared distances float64, ok, reranked)``, sorted by
    (distance, index); ``ok`` is False, with empty arrays, when ``q`` holds NaN or inf (the caller's checks then
    say so); ``reranked``: how many rows were re-ranked exactly.

    ``tau_coefficients`` ``(c0, c1, c2)``: the bound ``tau = c0 + c1 |q| + c2 |q|^2`` on ``|a_i - (e_i - qq)|`` of
    :class:`~baselines.index.ExactIndex` (rounding of ``a``, ``qq`` and the exact distances included), with
    ``qq = q @ q`` and ``a_i = ||d_i||^2 - 2 dots_i`` (float64). The candidates are the rows with
    ``a_i <= a_(k) + 2 tau`` (every true top-k row is one), re-ranked exactly in increasing ``a``; once ``k``
    exact distances are known, with ``e_k`` the k-th smallest, a row with ``a_i > e_k - qq + tau`` has a true
    distance above ``e_k``, and so have all rows after it: the re-rank stops there (typically after about half
    the candidates at 20,480 dimensions, where ``tau`` is widest). Every row is re-ranked when some ``a_i`` is
    not finite."""
    qq = _sq_norm(q)
    if not np.isfinite(qq):
        return np.empty(0, dtype=np.int64), np.empty(0), False, 0
    qn = np.sqrt(qq)
    tau = tau_coefficients[0] + qn * (tau_coefficients[1] + qn * tau_coefficients[2])
    n = dots.shape[0]
    a = np.empty(n)
    finite = True
    for i in range(n):
        a[i] = sqnorms[i] - 2.0 * np.float64(dots[i])
        finite = finite and np.isfinite(a[i])
    if finite:
        threshold = _kth_smallest(a, k) + 2.0 * tau
        m = 0
        for i in range(n):
            if a[i] <= threshold:
                m += 1
        cand = np.empty(m, dtype=np.int64)
        m = 0
        for i in range(n):
            if a[i] <= threshold:
                cand[m] = i
                m += 1
        cand = cand[np.argsort(a[cand])]
    else:
        threshold = np.inf
        cand = np.arange(n)
    best_sq = np.full(k, np.inf)
    best_idx = np.full(k, n, dtype=np.int64)
    sums, stack = np.empty((GROUP, leaves.shape[0])), np.empty(leaves.shape[0])
    group_sq = np.empty(GROUP)
    done = 0
    while done < cand.shape[0]:
        # the first k rows, then the next rows (at most GROUP at a time) that the bound cannot exclude: cand is
        # in increasing a, so the first row it excludes excludes every later one
        if done < k:
            end = min(done + GROUP, k)
        else:
            limit = best_sq[k - 1] - qq + tau if finite else np.inf
            end = done
            while end < cand.shape[0] and end - done < GROUP and a[cand[end]] <= limit:
                end += 1
        if end == done:
            break
        _exact_group(db, cand[done:end], q, leaves, program, levels, sums, stack, group_sq)
        for g in range(end - done):
            c, e = cand[done + g], group_sq[g]
            if e > best_sq[k - 1] or (e == best_sq[k - 1] and c > best_idx[k - 1]):
                continue
            j = k - 1
            while j > 0 and (best_sq[j - 1] > e or (best_sq[j - 1] == e and best_idx[j - 1] > c)):
                best_sq[j] = best_sq[j - 1]
                best_idx[j] = best_idx[j - 1]
                j -= 1
            best_sq[j] = e
            best_idx[j] = c
        done = end
    return best_idx, best_sq, True, done


def _self_check(kernels: SimpleNamespace) -> str | None:
    """None when both kernels equal numpy's sum bit for bit on this machine, else what differed: lengths
    around every block edge (perfect trees and others), magnitudes from 1e-30 to 1e30, writable and read-only
    databases, float64 and float32 queries (each of top_k's two compiled variants)."""
    rng = np.random.default_rng(20261223)
    rows = np.array([2, 0], dtype=np.int64)  # top_k: every row is a candidate (dots 0, tau infinite)
    for dim in (*range(1, 41), 127, 128, 129, 255, 256, 257, 1000, 2560, 8193, 20480):
        db = (rng.standard_normal((3, dim)) * 10.0 ** rng.integers(-30, 30, (3, 1))).astype(np.float32)
        sqnorms = np.zeros(3)
        for q in (rng.standard_normal(dim) * 10.0 ** float(rng.integers(-3, 3)), db[1] + np.float32(0.5)):
            reference = ((db.astype(np.float64) - q.astype(np.float64)) ** 2).sum(axis=1)
            for view in (db, _read_only(db)):
                got = kernels.exact_rows(view, rows, q.astype(np.float64), *summation_plan(dim))
                if not np.array_equal(got, reference[rows]):
                    return f"dimension {dim}: {got.tolist()} != numpy's {reference[rows].tolist()}"
                idx, sq, ok, _ = kernels.top_k(view, np.zeros(3, np.float32), sqnorms, q, 2, (np.inf, 0.0, 0.0),
                                            *summation_plan(dim))
                want = np.lexsort((np.arange(3), reference))[:2]
                if not ok or idx.tolist() != want.tolist() or not np.array_equal(sq, reference[want]):
                    return f"dimension {dim}, {q.dtype} query: top 2 {idx.tolist()} {sq.tolist()} != numpy's " \
                           f"{want.tolist()} {reference[want].tolist()}"
    return None


def _read_only(a: np.ndarray) -> np.ndarray:
    view = a.view()
    view.flags.writeable = False
    return view


def checked() -> SimpleNamespace | None:
    """The kernels (``exact_rows``, ``top_k``, with ``summation_plan`` and ``top_k_max``), compiled (or loaded
    from numba's cache) and checked against numpy; None, with a warning, when they do not equal numpy's sum on
    this machine: the callers then use numpy's own sum (same answers, slower). Called once per process, by
    :func:`baselines.index.kernels.compiled_sums`, which keeps the result."""
    kernels = SimpleNamespace(exact_rows=exact_rows, top_k=top_k, summation_plan=summation_plan,
                              top_k_max=TOP_K_MAX)
    problem = _self_check(kernels)
    if problem is not None:
        warnings.warn(f"the compiled exact re-rank differs from numpy's sum on this machine ({problem}); "
                      "ExactIndex uses numpy's sum instead (same answers, slower)", RuntimeWarning, stacklevel=2)
        return None
    return kernels
