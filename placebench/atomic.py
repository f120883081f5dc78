"""Atomic file writes: a result is either the complete new file or the previous one, never a torn mix.

Every writer in placebench and its baselines (reports, plots, checkpoints, descriptor caches, training
state) goes through these helpers: the data is written to a temporary file in the target's folder (same
filesystem, so the rename is atomic), flushed and fsynced, given the permissions a plain ``open`` would give
it (``mkstemp`` creates files 0600), and only then renamed over the target with :func:`os.replace`. On any
exception, ``KeyboardInterrupt`` included, the temporary file is removed and the target is untouched.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO

__all__ = ["atomic_file", "atomic_path", "atomic_write"]


def _default_mode(path: str | os.PathLike[str]) -> None:
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(path, 0o666 & ~umask)


def _fsync(path: str | os.PathLike[str]) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextmanager
def atomic_path(path: str | os.PathLike[str], *, suffix: str = ".tmp") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; when the block exits normally it replaces ``path``.

    For libraries that write by file name (``Figure.savefig``, ``numpy.save``, ``torch.save``): give them
    the yielded path, and keep the file's extension in ``suffix`` when the library looks at it.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix, dir=target.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        _fsync(tmp)
        _default_mode(tmp)
        os.replace(tmp, target)
    finally:
        Path(tmp).unlink(missing_ok=True)


@contextmanager
def atomic_file(path: str | os.PathLike[str], *, suffix: str = ".tmp") -> Iterator[BinaryIO]:
    """Yield a binary file handle whose content replaces ``path`` when the block exits normally."""
    with atomic_path(path, suffix=suffix) as tmp, open(tmp, "wb") as fh:
        yield fh
        fh.flush()


def atomic_write(path: str | os.PathLike[str], data: bytes | str) -> Path:
    """Write ``data`` (``str`` is encoded as UTF-8) to ``path`` atomically; return the path."""
    with atomic_file(path) as fh:
        fh.write(data.encode("utf-8") if isinstance(data, str) else data)
    return Path(path)
