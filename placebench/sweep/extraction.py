"""Sharded descriptor extraction: one database's descriptors computed as N Ray tasks, merged into the cache.

**The localizer protocol** (:class:`placebench.localizer.ShardedExtraction`; every localizer on the descriptor
pipeline, ``baselines.descriptor_localizer``, implements it)::

    localizer.extract(database, indices) -> np.ndarray     # float32 [len(indices), D]: exactly the rows
                                                           # build(database) computes for these images
    localizer.store_descriptors(database, descriptors)     # put the full [len(database), D] matrix in the
                                                           # cache build() reads; returns its path

``extract(database, [])`` does only the database-level preparation (e.g. fitting NetVLAD clusters, cached)
and returns a ``(0, D)`` array. A localizer with a ``batch_size`` attribute gets shard boundaries at
multiples of it, so every shard runs the very batches an unsharded build runs (bitwise-equal results).

:func:`extract_sharded` runs: one *plan* task (size of the database, preparation done once and cached), N
*shard* tasks (``extract`` over contiguous index ranges, returned through Ray's object store), one *merge*
task (``store_descriptors`` of the concatenation). Tasks rebuild the localizer from its name and arguments
(:func:`placebench.sweep.cells.make_localizer`), so nothing is pickled but JSON data and arrays; the
database is rebuilt from the env id and arguments in each task. A later ``build`` (a sweep cell, ``placebench
run``) then extracts nothing. On a cluster, the merge writes on the node that runs it: the cache must be a
shared filesystem (``PLACEBENCH_CACHE``) for other nodes to see it.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from placebench.errors import LocalizerError, PlacebenchError
from placebench.localizer import ShardedExtraction
from placebench.progress import show_progress
from placebench.sweep.cells import Cell, make_localizer

__all__ = ["ShardingError", "extract_for_cells", "extract_sharded", "shard_ranges"]


class ShardingError(PlacebenchError, ValueError):
    """Sharded extraction cannot run: a bad shard count, or a localizer without the extraction protocol."""


def shard_ranges(n: int, shards: int, *, align: int = 1) -> list[tuple[int, int]]:
    """``shards`` contiguous ``[start, stop)`` ranges covering ``range(n)``, boundaries at multiples of
    ``align``, as even as that allows; empty ranges are dropped (fewer shards than asked when ``n`` is small)."""
    if isinstance(shards, bool) or not isinstance(shards, int) or shards < 1:
        raise ShardingError(f"shards must be an integer >= 1, got {shards!r}")
    align = max(1, int(align))
    blocks = -(-n // align)
    cuts = [min(n, round(blocks * k / shards) * align) for k in range(shards + 1)]
    return [(a, b) for a, b in itertools.pairwise(cuts) if b > a]


def _database(env_id: str, env_args: dict[str, Any]) -> tuple[Any, Any]:
    import gymnasium

    import placebench  # noqa: F401 - registers the ids in a fresh worker

    env = gymnasium.make(env_id, **env_args)
    return env, env.unwrapped.database


def _check_protocol(localizer: Any, name: str) -> None:
    if not isinstance(localizer, ShardedExtraction):
        missing = [m for m in ("extract", "store_descriptors") if not callable(getattr(localizer, m, None))]
        raise ShardingError(f"localizer {name!r} ({type(localizer).__name__}) does not implement the sharded "
                            f"extraction protocol (missing {', '.join(missing)}; see placebench.sweep.extraction)")


def _plan_task(localizer: str, args: dict[str, Any], env_id: str, env_args: dict[str, Any], threads: int,
               shards: int) -> list[tuple[int, int]]:
    from placebench.threads import configure_threads

    configure_threads(threads)
    loc = make_localizer(localizer, args)
    _check_protocol(loc, localizer)
    env, db = _database(env_id, env_args)
    try:
        loc.extract(db, [])
        return shard_ranges(len(db), shards, align=int(getattr(loc, "batch_size", 1) or 1))
    finally:
        env.close()


def _shard_task(localizer: str, args: dict[str, Any], env_id: str, env_args: dict[str, Any], threads: int,
                start: int, stop: int) -> np.ndarray:
    from placebench.threads import configure_threads

    configure_threads(threads)
    loc = make_localizer(localizer, args)
    env, db = _database(env_id, env_args)
    try:
        rows = np.asarray(loc.extract(db, range(start, stop)))
    finally:
        env.close()
    if rows.ndim != 2 or rows.shape[0] != stop - start:
        raise LocalizerError(f"{localizer}: extract(database, range({start}, {stop})) returned shape {rows.shape}, "
                             f"expected ({stop - start}, D)")
    return rows


def _merge_task(localizer: str, args: dict[str, Any], env_id: str, env_args: dict[str, Any], threads: int,
                *parts: np.ndarray) -> str:
    from placebench.threads import configure_threads

    configure_threads(threads)
    loc = make_localizer(localizer, args)
    env, db = _database(env_id, env_args)
    try:
        return str(loc.store_descriptors(db, np.concatenate(parts, axis=0)))
    finally:
        env.close()


def extract_sharded(localizer: str, args: dict[str, Any], env_id: str, env_args: dict[str, Any], *,
                    shards: int, engine: dict[str, Any]) -> dict[str, Any]:
    """Extract the database of ``env_id(**env_args)`` for ``localizer(**args)`` as ``shards`` Ray tasks and
    store the merged descriptors in the localizer's cache (see the module docstring). ``engine``: the record
    :func:`placebench.sweep.engine.start_engine` returned. Returns ``{"path", "ranges", "seconds"}``."""
    from placebench.sweep.engine import ray_module

    ray = ray_module()
    if isinstance(shards, bool) or not isinstance(shards, int) or shards < 1:
        raise ShardingError(f"shards must be an integer >= 1, got {shards!r}")
    threads = int(engine["cpus_per_cell"])
    opts = {"num_cpus": threads, "max_retries": int(engine["max_retries"]), "retry_exceptions": False}
    t0 = time.perf_counter()
    try:
        ranges = ray.get(ray.remote(_plan_task).options(**opts).remote(localizer, args, env_id, env_args, threads,
                                                                       shards))
        parts = [ray.remote(_shard_task).options(**opts).remote(localizer, args, env_id, env_args, threads, a, b)
                 for a, b in ranges]
        path = ray.get(ray.remote(_merge_task).options(**opts).remote(localizer, args, env_id, env_args, threads,
                                                                      *parts))
    except ray.exceptions.RayTaskError as exc:
        cause = exc.cause if getattr(exc, "cause", None) is not None else exc
        if isinstance(cause, PlacebenchError):
            raise cause from None
        raise LocalizerError(f"sharded extraction of {localizer!r} on {env_id!r} failed: "
                             f"{type(cause).__name__}: {cause}") from None
    return {"localizer": localizer, "env": env_id, "path": path, "ranges": [list(r) for r in ranges],
            "seconds": time.perf_counter() - t0}


def extract_for_cells(cells: Sequence[Cell], *, shards: int, engine: dict[str, Any],
                      progress: bool = True) -> list[dict[str, Any]]:
    """Sharded extraction once per distinct (localizer, args, env, env_args) of ``cells``, before they run;
    localizers without the protocol are skipped (their cells extract in ``build`` as usual)."""
    from tqdm.auto import tqdm

    groups: dict[str, Cell] = {}
    for cell in cells:
        groups.setdefault(cell.database_key(), cell)
    done = []
    for cell in tqdm(list(groups.values()), desc="sharded extraction", unit="database",
                     disable=not show_progress(progress)):
        try:
            info = extract_sharded(cell.localizer, cell.args, cell.env, cell.env_args, shards=shards, engine=engine)
        except ShardingError as exc:
            info = {"localizer": cell.localizer, "env": cell.env, "skipped": str(exc)}
        done.append(info)
    return done
