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

from placebench.errors import OutputPathError

__all__ = ["atomic_file", "atomic_path", "atomic_write", "check_writable_dir"]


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


def check_writable_dir(path: str | os.PathLike[str], *, what: str = "output folder") -> Path:
    """Check, before any work starts, that ``path`` can be a folder the caller writes files into.

    ``path`` must be non-empty and either an existing directory or a path whose nearest existing ancestor
    is a directory (it is created later, by the writer); the directory that would receive the files must
    accept a new file, which is tried for real (a temporary file is created and removed), because
    permission bits do not tell the whole story (``/proc``, read-only mounts, root). Nothing is created.

    Raises :class:`~placebench.errors.OutputPathError` naming ``what``, the path and the reason. Returns
    ``Path(path)``.
    """
    text = os.fspath(path)
    if not str(text).strip():
        raise OutputPathError(f"{what}: an empty path; give a directory")
    target = Path(text)
    probe = target
    while not probe.exists():
        if probe.is_symlink():
            raise OutputPathError(f"{what} {str(target)!r}: {str(probe)!r} is a dangling symbolic link")
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        where = "is a file" if probe == target else f"lies under {str(probe)!r}, which is a file"
        raise OutputPathError(f"{what} {str(target)!r} {where}; expected a directory")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".placebench-write-check.", dir=probe)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise OutputPathError(f"{what} {str(target)!r}: cannot write in {str(probe)!r} ({reason})") from None
    os.close(fd)
    os.unlink(tmp)
    return target
