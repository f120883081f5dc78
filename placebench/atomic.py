"""Atomic file writes: a result is either the complete new file or the previous one, never a torn mix.

Every writer in placebench and its baselines (reports, plots, checkpoints, descriptor caches, training
state) goes through these helpers: the data is written to a temporary file in the target's folder (same
filesystem, so the rename is atomic), flushed and fsynced, given the permissions a plain ``open`` would give
it (``mkstemp`` creates files 0600), and only then renamed over the target with :func:`os.replace`. On any
exception, ``KeyboardInterrupt`` included, the temporary file is removed and the target is untouched.

A *set* of files that only make sense together (a report's ``queries.csv``, ``metadata.json`` and
``summary.json``) is replaced with :func:`replace_files` and read with :func:`read_files`:

- writers of one folder are serialised by :func:`folder_lock` (``fcntl.flock`` on ``DIR/.placebench.lock``,
  non-blocking: the second writer fails at once with :class:`~placebench.errors.FolderLockedError` naming
  the folder and writes nothing; the lock file is removed when the lock is released, and a killed holder's
  lock is released by the kernel);
- before touching the set, the files it replaces are hard-linked (copied where links are unsupported) into
  ``DIR/.placebench-previous/``, a rollback journal made visible by one ``rename``; then each new file is
  written with :func:`atomic_write`, the file that commits the set (``summary.json``) last; then the journal
  is retired by one ``rename`` and deleted. On an exception the journal is put back and the old files are
  exactly as they were;
- a reader takes the folder's files when they are consistent (the caller's ``check``: for a report, the
  hashes ``summary.json`` names), else the journal's (a save in progress or killed half-way: the old set,
  complete), but only a journal made for this very folder: it records the folder's device and inode
  (``.placebench-folder``), which a copied, unpacked or hand-made folder does not share. When neither is
  consistent, it reads again only if the bytes changed under it, so a hand-edited file is reported, never
  retried. Each file is read once; the caller parses the bytes it checked.

So at every instant, SIGKILL and power loss included, a reader finds the old set or the new one; and a folder
someone sent is exactly its visible files: a hidden ``.placebench-previous/`` in it is never read in their
place (the error mentions it), and the next save into the folder discards it. Temporary
names (``.placebench-previous``, ``.placebench-staging-*``, ``.placebench-done-*``, ``.NAME.*.tmp``) exist only
during a save; those of a killed save are rolled back and removed by the next save into the folder.

:func:`check_writable_target` checks an output path before any work is done, so a long computation never
ends in a permission error.
"""

from __future__ import annotations

import errno
import os
import shutil
import stat
import tempfile
import uuid
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager, suppress
from pathlib import Path
from typing import BinaryIO

from placebench.errors import FolderLockedError, UnwritablePathError

try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: an O_EXCL lock file instead (see folder_lock)
    fcntl = None  # type: ignore[assignment]

__all__ = ["LOCK_NAME", "PREVIOUS_NAME", "atomic_file", "atomic_path", "atomic_write", "check_writable_target",
           "folder_lock", "read_files", "replace_files"]

#: lock file of :func:`folder_lock`, inside the folder (exists only while a writer holds it)
LOCK_NAME = ".placebench.lock"
#: rollback journal of :func:`replace_files`: the previous set of files, complete, while a save runs
PREVIOUS_NAME = ".placebench-previous"
#: inside the journal: the device and inode of the folder it was made for (see :func:`_own_journal`)
JOURNAL_OWNER_NAME = ".placebench-folder"
_STAGING_PREFIX = ".placebench-staging-"
_DONE_PREFIX = ".placebench-done-"
#: how often :func:`read_files` reads again while the bytes keep changing under it
READ_ATTEMPTS = 50

#: ``check(folder, {name: bytes or None})`` -> the problem (an exception to raise) or ``None`` when consistent
Check = Callable[[Path, Mapping[str, "bytes | None"]], "Exception | None"]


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


def check_writable_target(path: str | os.PathLike[str], *, directory: bool = False,
                          what: str | None = None) -> Path:
    """Check up front that ``path`` can be written, so a long run does not end in ``PermissionError``.

    ``directory=False``: ``path`` is a file to be (re)placed, so it must not be a folder. ``directory=True``:
    ``path`` is a folder to write files into, so it must not be a file. Either way the nearest existing
    folder (``path`` itself for an existing folder, else its closest existing ancestor, in which missing
    folders would be created) must really accept a new file: a probe file is created and removed there, as
    ``pip`` does, because permission bits do not tell the whole story (root, read-only mounts, ``/proc``).
    Nothing is left behind. Returns ``Path(path)``; raises :class:`~placebench.errors.UnwritablePathError`
    naming ``what`` (default "output file" / "output folder"), the path and the reason.
    """
    kind = "folder" if directory else "file"
    name = what or f"output {kind}"
    text = os.fspath(path)
    if not str(text).strip():
        raise UnwritablePathError(f"{name}: an empty path; expected a {kind} name")
    target = Path(text)
    if not directory and target.is_dir():
        raise UnwritablePathError(f"{name} {str(target)!r} is a folder; expected a file name")
    probe = target if directory else target.parent
    while not probe.exists():
        if probe.is_symlink():
            raise UnwritablePathError(f"{name} {str(target)!r}: {str(probe)!r} is a dangling symbolic link")
        if probe.parent == probe:
            break
        probe = probe.parent
    if probe.exists() and not probe.is_dir():
        where = "is a file; expected a folder" if probe == target else \
            f"lies under {str(probe)!r}, which is a file, not a folder"
        raise UnwritablePathError(f"{name} {str(target)!r} {where}")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".placebench-write-test-", dir=probe)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise UnwritablePathError(f"{name} {str(target)!r}: cannot write in {str(probe)!r} ({reason})") from None
    os.close(fd)
    os.unlink(tmp)
    return target


@contextmanager
def folder_lock(directory: str | os.PathLike[str]) -> Iterator[Path]:
    """Hold the exclusive writer lock of ``directory`` (created if needed) for the block; yields the folder.

    Non-blocking: when another process holds it, raises :class:`~placebench.errors.FolderLockedError` at
    once, naming the folder (and the holder's process id when known), and nothing is written. POSIX:
    ``fcntl.flock`` on ``directory/.placebench.lock``, released by the kernel if the holder dies; the holder
    removes the file when it lets go (after checking on each take that the file it locked is still the one
    at that name, so a writer never holds a removed file). Elsewhere: the lock file created with
    ``O_EXCL`` (a killed holder leaves it; the error then says to delete it). Not re-entrant.
    """
    folder = Path(directory)
    if folder.exists() and not folder.is_dir():
        raise UnwritablePathError(f"{folder}: exists and is not a folder; expected a folder to write into")
    folder.mkdir(parents=True, exist_ok=True)
    lock = folder / LOCK_NAME
    if fcntl is None:  # not POSIX (tests monkeypatch fcntl away)
        fd = _take_exclusive_file(folder, lock)
    else:
        fd = _take_flock(folder, lock)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        yield folder
    finally:
        with suppress(OSError):
            lock.unlink()
        os.close(fd)


def _holder(lock: Path) -> str:
    try:
        pid = lock.read_text().strip()
    except (OSError, UnicodeDecodeError):
        return ""
    return f" (process {pid})" if pid.isdigit() else ""


def _take_flock(folder: Path, lock: Path) -> int:
    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise FolderLockedError(f"{folder}: another process is writing into this folder{_holder(lock)}; "
                                    "nothing was written (one writer per folder at a time)") from None
        except BaseException:
            os.close(fd)
            raise
        try:
            current = os.stat(lock)
        except FileNotFoundError:
            current = None
        if current is not None and os.path.samestat(os.fstat(fd), current):
            return fd
        os.close(fd)  # the previous holder removed this file as it let go: lock the new one


def _take_exclusive_file(folder: Path, lock: Path) -> int:
    try:
        return os.open(lock, os.O_RDWR | os.O_CREAT | os.O_EXCL, 0o666)
    except FileExistsError:
        raise FolderLockedError(f"{folder}: another process is writing into this folder{_holder(lock)}; "
                                f"nothing was written (if no save is running, delete {lock})") from None


def _fsync_dir(path: Path) -> None:
    """Make renames in ``path`` durable (a no-op where folders cannot be opened, e.g. Windows)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError as exc:
        if exc.errno not in (errno.EINVAL, errno.ENOTSUP, errno.EBADF):
            raise
    finally:
        os.close(fd)


def _link_or_copy(src: Path, dst: Path) -> None:
    try:
        os.link(src, dst)
    except OSError as exc:
        if exc.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV, errno.EMLINK):
            raise
        shutil.copy2(src, dst)  # a filesystem without hard links
        _fsync(dst)


#: ``limit(name, files read so far) -> the most bytes to read of name`` (see :func:`read_files`)
Limit = Callable[[str, Mapping[str, "bytes | None"]], "int | None"]


def _read_regular(path: Path, limit: int | None) -> bytes:
    """The bytes of the regular file ``path``, at most ``limit + 1`` of them (so a file longer than its limit
    is seen to be, without reading it all). Anything else (a FIFO, a device such as ``/dev/zero`` behind a
    link, a folder) raises ``OSError`` before a byte is read: opened non-blocking, so a FIFO cannot hang."""
    fd = os.open(path, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            kind = ("a FIFO" if stat.S_ISFIFO(mode) else "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode)
                    else "a folder" if stat.S_ISDIR(mode) else "a socket" if stat.S_ISSOCK(mode) else "not a file")
            raise OSError(errno.EINVAL, f"{kind}, not a regular file; only plain files are read", str(path))
        chunks, left = [], (limit + 1 if limit is not None else -1)
        while left:
            chunk = os.read(fd, min(left, 1 << 20) if left > 0 else 1 << 20)
            if not chunk:
                break
            chunks.append(chunk)
            if left > 0:
                left -= len(chunk)
        return b"".join(chunks)
    finally:
        os.close(fd)


def _read_set(folder: Path, names: Sequence[str], limit: Limit | None = None) -> dict[str, bytes | None]:
    """Each of ``names`` in ``folder`` (``None``: absent), the committing file (the last) first, so that
    ``limit`` can size the others from it."""
    out: dict[str, bytes | None] = {}
    for name in reversed(names):
        try:
            out[name] = _read_regular(folder / name, None if limit is None else limit(name, out))
        except FileNotFoundError:
            out[name] = None
    return {name: out[name] for name in names}


def _remove_tree(path: Path) -> None:
    """Retire ``path`` with one rename (so it is whole or gone), then delete it."""
    done = path.parent / f"{_DONE_PREFIX}{uuid.uuid4().hex[:12]}"
    os.rename(path, done)
    shutil.rmtree(done, ignore_errors=True)


def _restore(folder: Path, previous: Path, names: Sequence[str]) -> None:
    """Put the journal's files back in ``folder``; names of the set the journal lacks did not exist."""
    for name in names:
        saved = previous / name
        if saved.exists():
            tmp = folder / f".{name}.{uuid.uuid4().hex[:12]}.restore"
            try:
                _link_or_copy(saved, tmp)
                os.replace(tmp, folder / name)
            finally:
                with suppress(FileNotFoundError):
                    os.unlink(tmp)
        else:
            with suppress(FileNotFoundError):
                os.unlink(folder / name)
    _fsync_dir(folder)


def _recover(folder: Path, names: Sequence[str], check: Check) -> None:
    """Under the lock: finish what a killed save left (journal, staging folders, temporary files)."""
    previous = folder / PREVIOUS_NAME
    if previous.is_dir() or previous.is_symlink():
        if _own_journal(folder, previous) and check(folder, _read_set(folder, names)) is not None:
            _restore(folder, previous, names)  # killed half-way: roll back
        if previous.is_symlink():
            previous.unlink()
        else:
            _remove_tree(previous)  # it had completed (a stale journal), or it was not this folder's
    for entry in folder.iterdir():
        stale = entry.name.startswith((_STAGING_PREFIX, _DONE_PREFIX)) or any(
            entry.name.startswith(f".{n}.") and entry.name.endswith((".tmp", ".restore")) for n in names)
        if stale:
            if entry.is_dir() and not entry.is_symlink():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                with suppress(FileNotFoundError):
                    entry.unlink()


def replace_files(directory: str | os.PathLike[str], files: Mapping[str, bytes], *, check: Check) -> Path:
    """Replace the files ``files`` names in ``directory`` (created if needed) all together, or not at all.

    ``files`` maps a file name to its new bytes, in writing order: the last one should be the file that
    commits the set (it names the others' content, so ``check`` can tell a complete set from a mix).
    ``check(folder, {name: bytes or None})`` returns ``None`` when a set of bytes is consistent, else the
    exception describing the problem; it decides whether a killed earlier save had completed. Files not
    named are left alone. See the module docstring for the protocol. Raises
    :class:`~placebench.errors.FolderLockedError` when another process is writing the folder; on any other
    exception (``KeyboardInterrupt`` included) the previous files are put back and the exception
    propagates. Returns the folder.
    """
    names = list(files)
    with folder_lock(directory) as folder:
        _recover(folder, names, check)
        staging = folder / f"{_STAGING_PREFIX}{uuid.uuid4().hex[:12]}"
        previous = folder / PREVIOUS_NAME
        os.mkdir(staging)
        try:
            for name in names:
                if (folder / name).exists():
                    _link_or_copy(folder / name, staging / name)
            (staging / JOURNAL_OWNER_NAME).write_bytes(_folder_id(folder))
            _fsync_dir(staging)
            os.rename(staging, previous)  # the journal exists, whole, from here on
        except BaseException:
            shutil.rmtree(staging, ignore_errors=True)
            raise
        try:
            _fsync_dir(folder)
            for name in names:
                atomic_write(folder / name, files[name])
            _fsync_dir(folder)
        except BaseException:
            with suppress(Exception):  # if putting back fails too, the journal stays for readers and the next save
                _restore(folder, previous, names)
                _remove_tree(previous)
            raise
        with suppress(OSError):  # the new set is complete and durable; a journal left here is discarded later
            _remove_tree(previous)
            _fsync_dir(folder)
    return folder


def read_files(directory: str | os.PathLike[str], names: Sequence[str], *,
               check: Check, limit: Limit | None = None) -> tuple[Path, dict[str, bytes | None]]:
    """Read a set of files written by :func:`replace_files`: ``(folder read, {name: bytes or None})``.

    Each file is read once per attempt and the bytes returned are those ``check`` passed, so the caller
    parses exactly what was checked. The folder's own files are taken when consistent; otherwise those of
    the rollback journal (a save in progress or killed: the previous, complete set). When neither is
    consistent, the folder is read again only if its bytes changed meanwhile (a writer was active); if they
    did not, ``check``'s exception for the folder is raised. Only a journal :func:`replace_files` made for
    this very folder is read (:func:`_own_journal`); any other (a copied or hand-made folder) only adds a
    note to the error. No lock is taken: readers never block writers, nor each other.

    Only regular files are read (a FIFO, a device or a folder under one of ``names`` raises ``OSError``
    naming it, without blocking), and at most ``limit(name, files read so far) + 1`` bytes of each (``None``:
    no limit); the last of ``names`` is read first, so ``limit`` can take the others' sizes from it.
    """
    folder = Path(directory)
    seen: dict[str, bytes | None] | None = None
    for _ in range(READ_ATTEMPTS):
        current = _read_set(folder, names, limit)
        problem = check(folder, current)
        if problem is None:
            return folder, current
        previous = folder / PREVIOUS_NAME
        journal_present = previous.is_dir()
        if journal_present and _own_journal(folder, previous):
            journal = _read_set(previous, names, limit)
            if check(previous, journal) is None:
                return previous, journal
        if current == seen:
            raise _interrupted(problem, folder) if journal_present else problem
        seen = current
    raise problem


def _folder_id(folder: Path) -> bytes:
    st = os.stat(folder)
    return f"{st.st_dev}:{st.st_ino}\n".encode()


def _own_journal(folder: Path, previous: Path) -> bool:
    """Whether ``previous`` is the journal :func:`replace_files` made for ``folder`` itself: its
    ``.placebench-folder`` names this folder's device and inode (a copy, an unpacked archive or a hand-made
    folder has other ones, or none), and it is a real folder, not a link to one elsewhere."""
    try:
        if previous.is_symlink():
            return False
        return (previous / JOURNAL_OWNER_NAME).read_bytes() == _folder_id(folder)
    except OSError:
        return False


def _interrupted(problem: Exception, folder: Path) -> Exception:
    """``problem`` (same type) with a note that a rollback journal is present and why it is not read."""
    if _own_journal(folder, folder / PREVIOUS_NAME):
        return problem  # the folder's own journal was read and is inconsistent too: the problem says it all
    note = (f"; the hidden {folder / PREVIOUS_NAME} was not made by a save into this folder (a copied, "
            f"unpacked or hand-made folder), so placebench does not read it in place of the visible files")
    try:
        out = type(problem)(f"{problem}{note}")
    except Exception:  # an exception type with another constructor: keep it as it was
        return problem
    return out
