"""Report.save / Report.load under faults, SIGKILL, concurrent writers and readers racing a writer.

The invariant every test checks: at any instant, and after any failure, ``Report.load(dir)`` returns the
previous report or the new one, never an error and never a mix.
"""

from __future__ import annotations

import os
import shutil
import signal
import stat
import sys
import traceback

import numpy as np
import pytest

from placebench import atomic
from placebench.errors import FolderLockedError, ReportError
from placebench.report import Report

pytestmark = pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")

N_DB = 10
PUBLIC = ["metadata.json", "queries.csv", "summary.json"]
#: the os functions a save calls to change the file system (each call is one "step" of its sequence)
MUTATING = ("open", "mkdir", "link", "rename", "replace", "fsync", "unlink", "rmdir", "chmod")


def make_report(seed: int, n: int = 20) -> Report:
    rng = np.random.default_rng(seed)
    recs = []
    for i in range(n):
        centre = int(rng.integers(N_DB))
        recs.append({"episode": 0, "query": i, "answer": int(rng.integers(N_DB)), "confidence": float(rng.random()),
                     "ranking": [int(x) for x in rng.permutation(N_DB)[:3]],
                     "positives": list(range(max(0, centre - 1), min(N_DB, centre + 2))), "centre": centre})
    return Report.from_records(recs, n_db=N_DB, tolerance=1,
                               metadata={"localizer": {"name": f"toy-{seed}"}, "machine": {"cpu": "test"}})


@pytest.fixture(autouse=True)
def _no_fsync(monkeypatch):
    """fsync's kernel call is skipped (tests count it as a step): without a power cut it changes nothing a
    test can see, and on a busy disk it is most of a save's time."""
    monkeypatch.setattr(os, "fsync", lambda fd: None)


@pytest.fixture(scope="module")
def reports() -> tuple[Report, Report, Report]:
    return make_report(1), make_report(2), make_report(3)


def snapshot(directory) -> dict[str, bytes | None]:
    """Every entry of ``directory`` (recursively), so a leftover file or folder is noticed."""
    out: dict[str, bytes | None] = {}
    for root, dirs, files in os.walk(directory):
        for name in dirs:
            out[os.path.relpath(os.path.join(root, name), directory) + "/"] = None
        for name in files:
            path = os.path.join(root, name)
            with open(path, "rb") as fh:
                out[os.path.relpath(path, directory)] = fh.read()
    return out


def old_or_new(directory, old: Report, new: Report) -> str:
    loaded = Report.load(directory)
    if loaded == old:
        return "old"
    assert loaded == new, "the report loaded is neither the previous one nor the new one"
    return "new"


class Steps:
    """Wrap :data:`MUTATING` so a hook runs before each call (the hook may raise to fail that step)."""

    def __init__(self, monkeypatch, hook):
        self.n, self.names, self.busy = 0, [], False
        for name in MUTATING:
            real = getattr(os, name)
            monkeypatch.setattr(os, name, self._wrap(name, real, hook))

    def _wrap(self, name, real, hook):
        def call(*args, **kwargs):
            if self.busy:  # the hook's own file operations are not steps
                return real(*args, **kwargs)
            self.n += 1
            self.names.append(name)
            self.busy = True
            try:
                hook(self.n, name)
            finally:
                self.busy = False
            return real(*args, **kwargs)
        return call


def count_steps(tmp_path, monkeypatch, old, new) -> list[str]:
    target = tmp_path / "count"
    old.save(target)
    with monkeypatch.context() as m:
        steps = Steps(m, lambda k, name: None)
        new.save(target)
    return steps.names


def test_a_save_killed_before_any_step_leaves_the_old_or_the_new_report(tmp_path, monkeypatch, reports):
    """SIGKILL at every point of the sequence: the folder as it is just before step k, for every k."""
    old, new, third = reports
    target = tmp_path / "run"
    old.save(target)
    images = []

    def crash_image(k, name):  # what a SIGKILL before this call leaves on disk
        image = tmp_path / f"killed-before-{k:02d}-{name}"
        shutil.copytree(target, image, symlinks=True)
        journal_owner = image / atomic.PREVIOUS_NAME / atomic.JOURNAL_OWNER_NAME
        if journal_owner.is_file():  # the copy stands for the folder itself: its journal names the image
            journal_owner.write_bytes(atomic._folder_id(image))
        images.append(image)

    with monkeypatch.context() as m:
        steps = Steps(m, crash_image)
        new.save(target)
    assert len(images) == steps.n > 20
    seen = set()
    for image in images:
        seen.add(old_or_new(image, old, new))
        third.save(image)  # the next save rolls the killed one back, removes its leftovers and succeeds
        assert sorted(os.listdir(image)) == PUBLIC
        assert Report.load(image) == third
    assert seen == {"old", "new"}
    assert old_or_new(target, old, new) == "new" and sorted(os.listdir(target)) == PUBLIC


@pytest.mark.parametrize("persistent", [False, True], ids=["fails-once", "fails-from-then-on"])
def test_a_fault_at_any_step_leaves_the_old_report_exactly(tmp_path, monkeypatch, reports, persistent):
    """os.open/mkdir/link/rename/replace/fsync/unlink/... raising at step k (once, or at k and every later
    call, like a disk gone read-only): a save that raises leaves the previous report loadable; one that
    returns leaves the new one."""
    old, new, _ = reports
    names = count_steps(tmp_path, monkeypatch, old, new)
    # after summary.json is replaced the new report is visible; a persistent fault then blocks putting back
    visible_from = len(names) - names[::-1].index("replace") + 1
    template = tmp_path / "template"
    old.save(template)
    before = snapshot(template)
    outcomes = []
    for k in range(1, len(names) + 1):
        target = tmp_path / f"fault-at-{k:02d}"
        shutil.copytree(template, target)

        def fail(i, name, k=k):
            if i == k or (persistent and i > k):
                raise OSError(f"injected fault at step {i} ({name})")

        with monkeypatch.context() as m:
            Steps(m, fail)
            try:
                new.save(target)
                raised = False
            except OSError as exc:
                assert "injected" in str(exc)
                raised = True
        state = old_or_new(target, old, new)
        outcomes.append((k, raised, state))
        if not raised:
            assert state == "new"
        elif not persistent:  # the rollback succeeded: not a byte changed, no leftover
            assert state == "old" and snapshot(target) == before
            continue
        elif k < visible_from:  # the rollback failed too: the journal is what a load reads
            assert state == "old"
        new.save(target)  # without faults the next save works and cleans up
        assert sorted(os.listdir(target)) == PUBLIC and Report.load(target) == new
    assert any(r for _, r, _ in outcomes) and outcomes[-1][2] == "new"


def test_a_reader_between_any_two_steps_reads_the_old_or_the_new_report(tmp_path, monkeypatch, reports):
    old, new, _ = reports
    target = tmp_path / "run"
    old.save(target)
    seen = []
    with monkeypatch.context() as m:
        Steps(m, lambda k, name: seen.append(old_or_new(target, old, new)))
        new.save(target)
    assert seen[0] == "old" and "new" in seen
    assert seen == sorted(seen, key=["old", "new"].index)  # once new, never old again


def test_load_parses_the_bytes_it_hashed(tmp_path, monkeypatch, reports):
    """A writer replacing queries.csv right after the reader read it: the reader keeps the bytes it read."""
    old, new, _ = reports
    target = tmp_path / "run"
    old.save(target)
    other = tmp_path / "other"
    new.save(other)
    real = atomic._read_regular
    swapped = []

    def read_then_swap(path, limit):
        data = real(path, limit)
        if path.name == "queries.csv" and not swapped:
            swapped.append(path)
            (target / "queries.csv").write_bytes((other / "queries.csv").read_bytes())
        return data

    monkeypatch.setattr(atomic, "_read_regular", read_then_swap)
    assert Report.load(target) == old
    assert swapped


# --- real processes -------------------------------------------------------------------------------------
def fork(body) -> int:
    """Run ``body()`` in a forked child; its exit status is 0 when it returns, 1 when it raises."""
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        code = 1
        try:
            body()
            code = 0
        except BaseException:
            traceback.print_exc()
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)
    return pid


def wait_exit(pid: int) -> int:
    _, status = os.waitpid(pid, 0)
    return os.waitstatus_to_exitcode(status)


def saver(target, a: Report, b: Report, progress: int, *, per_step: bool = False):
    """A child body: save a, b, a, ... into ``target`` forever, writing a byte to ``progress`` after each
    save, or, with ``per_step``, before each step of a save too (so the parent can kill it at any step)."""
    def body():
        if per_step:  # the child's own copy of os: nothing to undo
            for name in MUTATING:
                real = getattr(os, name)
                setattr(os, name, lambda *a, _real=real, **k: (os.write(progress, b"s"), _real(*a, **k))[1])
        i = 0
        while True:
            (a if i % 2 else b).save(target)
            os.write(progress, b".")
            i += 1
    return body


def read_bytes(fd: int, n: int) -> None:
    got = 0
    while got < n:
        chunk = os.read(fd, n - got)
        assert chunk, "the saving child died"
        got += len(chunk)


def test_sigkill_of_a_saving_process_leaves_the_old_or_the_new_report(tmp_path, reports):
    old, new, _ = reports
    target = tmp_path / "run"
    old.save(target)
    rng = np.random.default_rng(0)
    seen = set()
    for _ in range(10):
        r, w = os.pipe()
        pid = fork(saver(target, old, new, w, per_step=True))
        os.close(w)
        read_bytes(r, int(rng.integers(1, 100)))  # let it run to a random step of its 1st-3rd save, kill it
        os.kill(pid, signal.SIGKILL)
        assert wait_exit(pid) == -signal.SIGKILL
        os.close(r)
        seen.add(old_or_new(target, old, new))
    assert seen == {"old", "new"}
    new.save(target)
    assert sorted(os.listdir(target)) == PUBLIC and Report.load(target) == new


def test_a_second_writer_fails_naming_the_folder_and_writes_nothing(tmp_path, reports):
    old, new, _ = reports
    target = tmp_path / "run"
    old.save(target)
    before = snapshot(target)
    with atomic.folder_lock(target):
        r, w = os.pipe()

        def body():
            try:
                new.save(target)
            except FolderLockedError as exc:
                os.write(w, str(exc).encode())
                return
            raise AssertionError("the second writer was not refused")

        assert wait_exit(fork(body)) == 0
        os.close(w)
        message = os.read(r, 4096).decode()
        os.close(r)
    assert str(target) in message and f"process {os.getpid()}" in message and "nothing was written" in message
    assert isinstance(FolderLockedError("x"), BlockingIOError)
    assert snapshot(target) == before  # the lock file is gone with its holder
    new.save(target)  # and the folder is free again
    assert Report.load(target) == new


def test_two_processes_saving_into_one_folder(tmp_path, reports):
    """Each save either completes or is refused with FolderLockedError; the folder always holds one report."""
    a, b, _ = reports
    target = tmp_path / "run"
    a.save(target)

    def writer(report):
        def body():
            for _ in range(25):
                try:
                    report.save(target)
                except FolderLockedError as exc:
                    assert str(target) in str(exc)
        return body

    pids = [fork(writer(a)), fork(writer(b))]
    assert [wait_exit(p) for p in pids] == [0, 0]
    assert Report.load(target) in (a, b)
    assert sorted(os.listdir(target)) == PUBLIC


def test_a_reader_racing_a_writer_process_reads_the_old_or_the_new_report(tmp_path, reports):
    old, new, _ = reports
    target = tmp_path / "run"
    old.save(target)
    r, w = os.pipe()
    pid = fork(saver(target, old, new, w))
    os.close(w)
    try:
        read_bytes(r, 1)
        seen = {old_or_new(target, old, new) for _ in range(40)}
    finally:
        os.kill(pid, signal.SIGKILL)
        wait_exit(pid)
        os.close(r)
    assert seen <= {"old", "new"}
    old_or_new(target, old, new)


# --- permissions, lock fallback, errors -----------------------------------------------------------------
@pytest.mark.parametrize(("umask", "mode"), [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_report_files_honour_the_umask(tmp_path, reports, umask, mode):
    old, new, _ = reports
    previous = os.umask(umask)
    try:
        old.save(tmp_path / "run")
        modes = {n: stat.S_IMODE((tmp_path / "run" / n).stat().st_mode) for n in PUBLIC}
        new.save(tmp_path / "run")  # replacing keeps them ordinary files too
        again = {n: stat.S_IMODE((tmp_path / "run" / n).stat().st_mode) for n in PUBLIC}
    finally:
        os.umask(previous)
    assert modes == again == dict.fromkeys(PUBLIC, mode)


def test_without_fcntl_the_lock_is_an_exclusive_file(tmp_path, monkeypatch, reports):
    old, new, _ = reports
    monkeypatch.setattr(atomic, "fcntl", None)
    target = tmp_path / "run"
    old.save(target)
    with atomic.folder_lock(target):
        assert (target / atomic.LOCK_NAME).is_file()
        with pytest.raises(FolderLockedError, match=r"delete .*\.placebench\.lock"):
            new.save(target)
    new.save(target)
    assert sorted(os.listdir(target)) == PUBLIC and Report.load(target) == new


def test_unreadable_report_file_is_a_report_error(tmp_path, reports):
    old, _, _ = reports
    old.save(tmp_path / "run")
    (tmp_path / "run" / "queries.csv").unlink()
    (tmp_path / "run" / "queries.csv").mkdir()  # readable by nobody as a file, root included
    with pytest.raises(ReportError, match=r"queries\.csv: cannot be read"):
        Report.load(tmp_path / "run")


def test_saving_over_a_file_names_it(tmp_path, reports):
    from placebench.errors import UnwritablePathError

    (tmp_path / "run").write_text("not a folder")
    with pytest.raises(UnwritablePathError, match=r"run: exists and is not a folder"):
        reports[0].save(tmp_path / "run")
    assert (tmp_path / "run").read_text() == "not a folder"
