"""The on-disk descriptor cache's concurrency rule: compute-and-write under an exclusive file lock.

Several sweep workers on one machine may build the same localizer on the same database at once. Without a
lock each would find no cache entry and extract the whole database; with :func:`load_or_compute` the first
takes the lock, computes and writes the entry (atomically), the others wait on the lock and then load what
it wrote. The lock is ``fcntl.flock`` on a ``.<entry>.lock`` file beside the entry: advisory, per machine,
released by the kernel when its holder dies (a killed worker never leaves a stale lock). On filesystems
without ``flock`` support (some network filesystems) and on Windows the lock degrades to none: entries are
still written atomically, so the worst case is work done twice, never a torn file.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

import numpy as np

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

__all__ = ["cache_lock", "database_key", "load_or_compute", "module_digest"]

T = TypeVar("T")


@contextmanager
def cache_lock(entry: str | os.PathLike[str]) -> Iterator[None]:
    """Hold the exclusive lock of cache entry ``entry`` (waits while another process or thread holds it)."""
    path = Path(entry)
    path.parent.mkdir(parents=True, exist_ok=True)
    lock = path.parent / f".{path.name}.lock"
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX)
            except OSError:  # no flock on this filesystem: atomic writes only
                pass
        yield
    finally:
        os.close(fd)  # closing the descriptor releases the lock


def load_or_compute(entry: str | os.PathLike[str], load: Callable[[], T | None], compute: Callable[[], T]) -> T:
    """``load()`` the cache entry if it is there and valid (``load`` returns ``None`` otherwise), else
    ``compute()`` it (which writes the entry); both under :func:`cache_lock`, so concurrent callers compute
    once."""
    with cache_lock(entry):
        found = load()
        if found is not None:
            return found
        return compute()


def module_digest(module: Any) -> str:
    """SHA-256 (16 hex digits) of a torch module's state: every tensor's name, dtype, shape and bytes."""
    h = hashlib.sha256()
    for key, value in sorted(module.state_dict().items()):
        t = value.detach().cpu().contiguous()
        h.update(f"{key}:{t.dtype}:{tuple(t.shape)};".encode())
        h.update(t.float().numpy().tobytes() if str(t.dtype) == "torch.bfloat16" else t.numpy().tobytes())
    return h.hexdigest()[:16]


def database_key(database: Any, sample: int = 3) -> str | None:
    """``Traverse.fingerprint()`` plus the bytes of a few images (first, middle, last), or ``None`` when the
    database has no fingerprint (then nothing is cached)."""
    fp = getattr(database, "fingerprint", None)
    if not callable(fp):
        return None
    n = len(database)
    h = hashlib.sha256()
    for i in sorted({0, n // 2, n - 1})[:sample]:
        img = np.ascontiguousarray(database[i])
        h.update(f"{i}:{img.shape}:{img.dtype}|".encode())
        h.update(img.tobytes())
    return f"{fp()}|{h.hexdigest()[:16]}"
