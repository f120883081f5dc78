"""placebench.atomic: a write either completes or leaves the previous file, and never leaves debris."""

from __future__ import annotations

import os
import stat

import pytest

from placebench.atomic import atomic_file, atomic_path, atomic_write


def _debris(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.startswith("."))


def test_write_creates_parents_and_replaces(tmp_path):
    target = tmp_path / "a" / "b" / "x.txt"
    atomic_write(target, "first")
    atomic_write(target, b"second")
    assert target.read_text() == "second"
    assert _debris(target.parent) == []


def test_failure_keeps_the_previous_file_and_removes_the_temporary(tmp_path):
    target = tmp_path / "x.bin"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError, match="boom"), atomic_file(target) as fh:
        fh.write(b"half of the new")
        raise RuntimeError("boom")
    assert target.read_bytes() == b"old"
    assert _debris(tmp_path) == []


def test_interrupt_is_handled_like_a_failure(tmp_path):
    target = tmp_path / "x.bin"
    with pytest.raises(KeyboardInterrupt), atomic_path(target, suffix=".png") as tmp:
        tmp.write_bytes(b"partial")
        raise KeyboardInterrupt
    assert not target.exists()
    assert _debris(tmp_path) == []


def test_path_keeps_the_suffix_and_the_file_gets_ordinary_permissions(tmp_path):
    target = tmp_path / "plot.png"
    with atomic_path(target, suffix=".png") as tmp:
        assert tmp.suffix == ".png" and tmp.parent == tmp_path
        tmp.write_bytes(b"png")
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(target.stat().st_mode) == 0o666 & ~umask
    assert target.read_bytes() == b"png"


def test_check_writable_target(tmp_path):
    from placebench.atomic import check_writable_target
    from placebench.errors import UnwritablePathError

    (tmp_path / "file.txt").write_text("x")
    assert check_writable_target(tmp_path / "new" / "deeper" / "plot.png") == tmp_path / "new" / "deeper" / "plot.png"
    assert check_writable_target(tmp_path / "file.txt") == tmp_path / "file.txt"  # replacing a file is fine
    assert check_writable_target(tmp_path / "runs" / "x", directory=True)
    assert check_writable_target(tmp_path, directory=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file.txt"]  # nothing created, no probe left
    with pytest.raises(UnwritablePathError, match=r"lies under '.*file\.txt', which is a file"):
        check_writable_target(tmp_path / "file.txt" / "plot.png")
    with pytest.raises(UnwritablePathError, match="is a folder; expected a file name"):
        check_writable_target(tmp_path)
    with pytest.raises(UnwritablePathError, match="is a file; expected a folder"):
        check_writable_target(tmp_path / "file.txt", directory=True)
    with pytest.raises(UnwritablePathError, match="empty"):
        check_writable_target("")
    assert isinstance(UnwritablePathError("x"), OSError)
    if os.path.isdir("/proc/self"):  # permission bits say root may write there; creating a file says no
        with pytest.raises(UnwritablePathError, match=r"'/proc/placebench\.png': cannot write in '/proc'"):
            check_writable_target("/proc/placebench.png")
        with pytest.raises(UnwritablePathError, match="cannot write in '/proc'"):
            check_writable_target("/proc/placebench-runs/x", directory=True)
