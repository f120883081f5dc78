"""The descriptor store: one on-disk format for every descriptor localizer's database descriptors.

An entry is two files in one folder (default ``$PLACEBENCH_CACHE/descriptors``, else
``~/.cache/placebench/descriptors``)::

    <localizer>-<key>.npy    float32 [n, D], the rows build() computes, in database order
    <localizer>-<key>.json   the sidecar: {"format", "localizer", "config", "database", "n", "dim", "crc32"}

``key`` hashes the format version, the localizer's descriptor configuration (what the descriptors depend on:
class, network weights, preprocessing, precision) and the database key
(:func:`baselines.descriptor_cache.database_key`: ``Traverse.fingerprint()`` plus a few images).

**Every read is checked** against what the caller would compute: the sidecar's database key and
configuration must equal the caller's, its row count the database's, the array must be float32 ``[n, dim]``
with the sidecar's CRC-32 of its bytes (a ``.npy`` copied over from another entry or another dataset has
another checksum) and finite. An entry that fails any check is never used: the store says so once (a
:class:`StaleEntryWarning` naming the file and the reason), the caller recomputes and the entry is
rewritten, so a damaged entry never blocks later runs. The checksum detects accidents (copies, torn or
edited files), not a forger who rewrites the sidecar too: a cache is as trusted as its folder.

Caches of earlier versions (``$PLACEBENCH_CACHE/global`` and ``.../unified``, no sidecar or another format)
are ignored, never read: their files can be deleted.

Writes are atomic (:func:`placebench.atomic.atomic_path`) and, with :meth:`DescriptorStore.load_or_compute`,
done once per machine by concurrent workers (:func:`baselines.descriptor_cache.cache_lock`).
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import warnings
import zlib
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from baselines.descriptor_cache import cache_lock, database_key
from baselines.descriptor_files import write_descriptors
from placebench.atomic import atomic_write
from placebench.errors import LocalizerError

__all__ = ["FORMAT", "DescriptorStore", "StaleEntryWarning", "StoreEntry", "default_store_folder"]

#: the entry format; bump when the meaning of a stored entry changes (old entries are then never read)
FORMAT = 2
_CRC_BLOCK = 1 << 26  # bytes per checksum call: bounds what a memory-mapped entry pulls in at once


class StaleEntryWarning(UserWarning):
    """A descriptor cache entry failed its checks on read (named, with why) and is recomputed."""


def default_store_folder() -> Path:
    """``$PLACEBENCH_CACHE/descriptors`` (default ``~/.cache/placebench/descriptors``)."""
    root = os.environ.get("PLACEBENCH_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "placebench")
    return Path(root) / "descriptors"


def _crc32(arr: np.ndarray) -> int:
    view = memoryview(np.ascontiguousarray(arr)).cast("B")
    crc = 0
    for start in range(0, len(view), _CRC_BLOCK):
        crc = zlib.crc32(view[start:start + _CRC_BLOCK], crc)
    return crc


@dataclass(frozen=True)
class StoreEntry:
    """One entry: its ``.npy`` path and what its sidecar must say (all but the array's own ``dim`` and checksum)."""

    path: Path
    localizer: str
    config: Mapping[str, Any]
    database: str

    @property
    def sidecar(self) -> Path:
        return self.path.with_suffix(".json")


def _canonical(value: Any) -> Any:
    """``value`` as JSON would give it back (tuples become lists...), so a sidecar compares equal."""
    return json.loads(json.dumps(value, sort_keys=True, default=str))


class DescriptorStore:
    """Entries in ``folder`` (module docstring)."""

    def __init__(self, folder: str | os.PathLike[str] | None = None) -> None:
        self.folder = Path(folder) if folder is not None else default_store_folder()

    def entry(self, localizer: str, config: Mapping[str, Any], database: Any) -> StoreEntry | None:
        """The entry of ``localizer`` with descriptor configuration ``config`` on ``database``; ``None`` when the
        database has no fingerprint (nothing is stored then)."""
        db_key = database_key(database)
        if db_key is None:
            return None
        config = _canonical(config)
        key = json.dumps({"format": FORMAT, "config": config, "database": db_key}, sort_keys=True)
        digest = hashlib.sha256(key.encode()).hexdigest()[:24]
        return StoreEntry(self.folder / f"{localizer}-{digest}.npy", localizer, config, db_key)

    def read(self, entry: StoreEntry, n: int) -> np.ndarray | None:
        """The entry's descriptors (memory-mapped, read-only) if it is there and passes every check, else
        ``None``; a present entry that fails a check is reported once (:class:`StaleEntryWarning`)."""
        if not entry.path.is_file():
            return None
        arr, why = self._checked(entry, n)
        if why is not None:
            warnings.warn(StaleEntryWarning(f"descriptor cache entry {str(entry.path)!r} is not used: {why}; "
                                            "recomputing it"), stacklevel=3)
        return arr

    def _checked(self, entry: StoreEntry, n: int) -> tuple[np.ndarray | None, str | None]:
        try:
            meta = json.loads(entry.sidecar.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return None, f"its sidecar {entry.sidecar.name} is missing"
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            return None, f"its sidecar {entry.sidecar.name} is unreadable ({exc})"
        if not isinstance(meta, dict):
            return None, f"its sidecar {entry.sidecar.name} is not a JSON object"
        expected = {"format": FORMAT, "localizer": entry.localizer, "database": entry.database, "n": int(n),
                    "config": entry.config}
        for field, want in expected.items():
            if meta.get(field) != want:
                return None, f"the sidecar's {field} is {meta.get(field)!r}, expected {want!r}"
        try:
            arr = np.load(entry.path, mmap_mode="r", allow_pickle=False)
        except (OSError, ValueError):
            return None, "it is not a readable .npy array of numbers"
        if arr.dtype != np.float32 or arr.shape != (int(n), meta.get("dim")):
            return None, f"it holds {arr.dtype} {arr.shape}, its sidecar says float32 ({n}, {meta.get('dim')})"
        if _crc32(arr) != meta.get("crc32"):
            return None, "its bytes do not match the sidecar's checksum (copied from another entry, or edited)"
        if not np.isfinite(arr).all():
            return None, "it holds NaN or inf"
        return arr, None

    def write(self, entry: StoreEntry, batches: Iterable[np.ndarray], n: int, dim: int | None = None) -> np.ndarray:
        """Stream row batches into the entry (the array first, then the sidecar that vouches for it) and return
        the stored array (memory-mapped). ``dim``: the row length (default: the first batch's). A batch with NaN
        or inf is refused (:class:`~placebench.errors.LocalizerError`), never stored."""
        it = iter(batches)
        first = next(it, None)
        if first is None:
            raise LocalizerError(f"{entry.localizer}: no descriptor rows to store in {str(entry.path)!r}")
        width = int(np.asarray(first).shape[-1]) if dim is None else int(dim)

        def finite() -> Iterator[np.ndarray]:
            done = 0
            for batch in itertools.chain([first], it):
                b = np.asarray(batch)
                if not np.isfinite(b).all():
                    row = done + int(np.flatnonzero(~np.isfinite(b).all(axis=-1))[0])
                    raise LocalizerError(f"{entry.localizer}: the descriptor of database image {row} holds NaN or "
                                         f"inf; not stored in {str(entry.path)!r}")
                done += len(b)
                yield b

        write_descriptors(entry.path, n, width, finite(), dtype="float32")
        arr = np.load(entry.path, mmap_mode="r", allow_pickle=False)
        atomic_write(entry.sidecar, json.dumps(
            {"format": FORMAT, "localizer": entry.localizer, "database": entry.database, "n": int(n),
             "dim": width, "crc32": _crc32(arr), "config": entry.config}, indent=1, sort_keys=True))
        return arr

    def load_or_compute(self, entry: StoreEntry, n: int, batches: Callable[[], Iterable[np.ndarray]],
                        dim: int | None = None) -> tuple[np.ndarray, bool]:
        """``(descriptors, hit)``: the checked entry, or ``batches()`` streamed into it; under the entry's lock, so
        concurrent workers on one machine compute once and the others read what it wrote."""
        with cache_lock(entry.path):
            found = self.read(entry, n)
            if found is not None:
                return found, True
            return self.write(entry, batches(), n, dim), False
