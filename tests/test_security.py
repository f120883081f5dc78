"""Threats from files and names other people made (issue 21): each test is one threat placebench refuses.

A benchmark reads downloaded datasets, sweep specs copied from a paper's repository, reports sent by others.
None of them may run code, hang the reader, exhaust its memory or rewrite the terminal. The payloads here are
built so that nothing dangerous runs even on code that fails the test: a "code execution" payload calls
``open(marker, "w")`` (a real attack would name ``os.system``), so the proof it ran is a marker file.
"""

from __future__ import annotations

import pickle
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from placebench.datasets import from_vprbench
from placebench.datasets.gt_files import read_object_npy
from placebench.errors import PlacebenchError, UnsafeFileError


class _OpensAFile:
    """Unpickling this calls ``open(marker, "w")``: the stand-in for a ``__reduce__`` that runs a command."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (open, (str(self.marker), "w"))


def _vprbench_tree(root: Path, n: int = 3) -> Path:
    for folder in ("query", "ref"):
        (root / folder).mkdir(parents=True)
        for i in range(n):
            Image.fromarray(np.full((4, 4, 3), i * 40, np.uint8)).save(root / folder / f"{i}.png")
    return root


def _save_rows(path: Path, rows: list) -> None:
    arr = np.empty((len(rows), 2), dtype=object)
    for r, (qi, pos) in enumerate(rows):
        arr[r, 0], arr[r, 1] = qi, pos
    np.save(path, arr, allow_pickle=True)


# --- code execution -----------------------------------------------------------------------------------------
def test_vprbench_ground_truth_pickle_cannot_run_code(tmp_path):
    """Threat: a VPR-Bench ``ground_truth_new.npy`` (a pickled object array) whose object has a ``__reduce__``
    runs a command when the dataset is loaded (``placebench run --env placebench/VPRBench-v0``, sweep checks).
    It is refused before anything in it is called, naming the file and the class it tried to load."""
    root = _vprbench_tree(tmp_path / "vb")
    marker = tmp_path / "ran"
    _save_rows(root / "ground_truth_new.npy", [[0, [0]], [1, _OpensAFile(marker)], [2, [2]]])
    with pytest.raises(UnsafeFileError, match=r"ground_truth_new\.npy.*io\.open") as info:
        from_vprbench(root)
    assert not marker.exists(), "the pickle's payload ran"
    assert isinstance(info.value, PlacebenchError)


def test_vprbench_env_refuses_a_hostile_ground_truth(tmp_path):
    """Threat: the same file reached through ``gymnasium.make("placebench/VPRBench-v0", root=...)``, the path
    ``placebench run`` takes: refused with the same typed error, and the payload never runs."""
    import gymnasium

    import placebench  # noqa: F401  (registers the environments)

    root = _vprbench_tree(tmp_path / "vb")
    marker = tmp_path / "ran"
    _save_rows(root / "ground_truth_new.npy", [[0, [0]], [1, [1]], [2, _OpensAFile(marker)]])
    with pytest.raises(UnsafeFileError, match=r"io\.open"):
        gymnasium.make("placebench/VPRBench-v0", root=str(root))
    assert not marker.exists()


def test_object_npy_never_imports_the_module_it_names(tmp_path):
    """Threat: a pickle naming a module's attribute imports that module, and importing can itself run code.
    The restricted unpickler refuses by name, before any import (checked on a module with an import-time
    side effect, run in a fresh interpreter so this process's imports do not matter)."""
    path = tmp_path / "gt.npy"
    arr = np.empty(1, dtype=object)
    arr[0] = 0
    np.save(path, arr, allow_pickle=True)
    data = path.read_bytes()
    # swap the array's pickle for one that asks for ``this.s`` (importing ``this`` prints the Zen of Python)
    header_end = data.index(b"\n") + 1
    path.write_bytes(data[:header_end] + pickle.dumps(None, protocol=3)[:2] + b"cthis\ns\n.")
    code = ("import sys\nfrom placebench.datasets.gt_files import read_object_npy\n"
            f"try:\n    read_object_npy({str(path)!r}, what='gt')\nexcept Exception as e:\n"
            "    print(type(e).__name__, e)\nprint('this' in sys.modules)\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60).stdout
    assert out.startswith("UnsafeFileError") and "this.s" in out and str(path) in out
    assert out.strip().endswith("False") and "Beautiful is better" not in out


@pytest.mark.parametrize("numpy1", [False, True], ids=["numpy2-names", "numpy1-names"])
def test_real_vprbench_object_arrays_still_load(tmp_path, numpy1):
    """Not a threat: what real VPR-Bench files hold (rows of ints, int lists and int64 arrays, written by
    numpy 2 or by numpy 1, which names ``numpy.core``) loads exactly as ``numpy.load`` reads it."""
    path = tmp_path / "gt.npy"
    rows = [[0, np.array([0, 1], dtype=np.int64)], [np.int64(1), [1]], [2, []], [3, 2]]
    _save_rows(path, rows)
    if numpy1:  # numpy 1's np.save: a protocol-3 pickle whose globals say numpy.core
        arr = np.load(path, allow_pickle=True)  # our own file, written just above
        body = pickle.dumps(arr, protocol=3).replace(b"cnumpy._core.multiarray\n", b"cnumpy.core.multiarray\n")
        assert b"cnumpy.core.multiarray\n" in body
        with path.open("wb") as f:
            np.lib.format.write_array_header_1_0(f, {"descr": "|O", "fortran_order": False, "shape": arr.shape})
            f.write(body)
    got = read_object_npy(path, what="gt")
    assert got.dtype == object and got.shape == (4, 2)
    assert [int(got[r, 0]) for r in range(4)] == [0, 1, 2, 3]
    assert [np.asarray(got[r, 1]).tolist() for r in range(4)] == [[0, 1], [1], [], 2]
    plain = tmp_path / "plain.npy"
    np.save(plain, np.arange(6).reshape(2, 3))
    assert read_object_npy(plain, what="gt").tolist() == [[0, 1, 2], [3, 4, 5]]


@pytest.mark.parametrize("spec", ["builtins:open", "io:open", "pathlib:Path.touch"])
def test_sweep_spec_import_path_cannot_name_an_arbitrary_callable(tmp_path, spec):
    """Threat: a sweep spec copied from elsewhere names ``localizer = "os:system"`` with
    ``args = {command = "..."}``, which the sweep calls to "build the localizer". An import-path localizer
    must resolve to a ``placebench.Localizer`` subclass or a declared factory; anything else is refused at spec
    checking and at cell start, before it is called (here ``open(file, "w")`` would create the marker)."""
    from placebench.errors import LocalizerError
    from placebench.sweep.cells import make_localizer
    from placebench.sweep.spec import SweepSpecError, check_cells, parse_spec

    marker = tmp_path / "ran"
    args = {"self": str(marker)} if spec.endswith("touch") else {"file": str(marker), "mode": "w"}
    parsed = parse_spec({"fixed": {"localizer": spec, "args": args}}, source="s.toml")
    with pytest.raises(SweepSpecError, match=r"not a placebench\.Localizer subclass"):
        check_cells(parsed.cells, source="s.toml")
    with pytest.raises(LocalizerError, match=rf"{re.escape(repr(spec))}.*refused without calling it"):
        make_localizer(spec, args)
    assert not marker.exists()


def test_sweep_spec_import_path_admits_localizers_and_declared_factories():
    """Not a threat: a ``Localizer`` subclass (the sweep's test localizers) and a function declared with
    ``@placebench.localizer.declare_factory`` still resolve and build."""
    from placebench.localizer import Localizer, declare_factory, is_localizer_factory
    from placebench.sweep.cells import localizer_factory_for, make_localizer

    assert issubclass(localizer_factory_for("placebench.sweep.testing:BusyLocalizer"), Localizer)
    assert isinstance(make_localizer("placebench.sweep.testing:FailingLocalizer", {"seed": 1}), Localizer)

    def plain(seed: int = 0):
        return None

    assert not is_localizer_factory(plain) and is_localizer_factory(declare_factory(plain))


# --- resource exhaustion --------------------------------------------------------------------------------------
def _saved_report(path: Path) -> Path:
    from placebench.report import Report

    recs = [{"episode": 0, "query": i, "answer": i, "confidence": 1.0, "positives": [i]} for i in range(4)]
    Report.from_records(recs, n_db=4, metadata={"localizer": {"name": "toy"}}).save(path)
    return path


def _load_in_child(run: Path) -> str:
    """``Report.load(run)`` in a fresh interpreter with a time and memory limit: returns what it printed, so a
    hang or a memory blow-up fails the test instead of the test run."""
    code = ("import resource, sys\nresource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))\n"
            "from placebench.report import Report\n"
            f"try:\n    Report.load({str(run)!r})\nexcept Exception as e:\n    print(type(e).__name__, e)\n")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    return done.stdout + done.stderr


@pytest.mark.skipif(not hasattr(__import__("os"), "mkfifo"), reason="needs FIFOs")
def test_a_fifo_report_file_does_not_hang_the_reader(tmp_path):
    """Threat: ``queries.csv`` is a FIFO (named pipe): opening it to read blocks forever, and every
    ``placebench leaderboard`` over the folder hangs. Only regular files are read, opened without blocking."""
    import os

    run = _saved_report(tmp_path / "run")
    (run / "queries.csv").unlink()
    os.mkfifo(run / "queries.csv")
    out = _load_in_child(run)
    assert out.startswith("ReportError") and "queries.csv" in out and "a FIFO, not a regular file" in out


def test_a_link_to_an_endless_file_does_not_exhaust_memory(tmp_path):
    """Threat: ``queries.csv`` is a link to ``/dev/zero`` (or to a huge file): reading it whole exhausts
    memory. A device is refused as not a regular file, and no file is read past the size ``summary.json``
    records for it."""
    run = _saved_report(tmp_path / "run")
    (run / "queries.csv").unlink()
    (run / "queries.csv").symlink_to("/dev/zero")
    out = _load_in_child(run)
    assert out.startswith("ReportError") and "queries.csv" in out and "a device, not a regular file" in out
    big = tmp_path / "big.csv"
    with big.open("wb") as f:
        f.truncate(3 << 30)  # sparse: 3 GiB of zeros, more than the child may allocate
    (run / "queries.csv").unlink()
    (run / "queries.csv").symlink_to(big)
    out = _load_in_child(run)
    assert out.startswith("ReportError") and "larger than the" in out and "queries.csv" in out


# --- what names do on a screen -------------------------------------------------------------------------------
def _named_run(root: Path, localizer: str, dataset: str) -> Path:
    from placebench.report import Report

    recs = [{"episode": 0, "query": i, "answer": i if i % 2 else -1, "confidence": 0.2 * i, "positives": [i]}
            for i in range(5)]
    md = {"localizer": {"name": localizer}, "dataset": {"name": dataset, "fingerprint": "fp"},
          "protocol": {"name": "full"}}
    path = root / f"run{len(list(root.iterdir())) if root.exists() else 0}"
    Report.from_records(recs, n_db=5, metadata=md).save(path)
    return path


@pytest.mark.parametrize("name", [r"$\frac{1}{$", "cost $5 and $6", r"$\undefinedmacro$", "a_b^c $x$"])
def test_dollar_signs_in_names_are_drawn_as_plain_text(tmp_path, name):
    """Threat: a ``$...$`` in a dataset or localizer name is parsed by matplotlib as mathtext; a malformed one
    crashes ``placebench leaderboard --plot`` (and a sweep's plot). Every label is drawn as the literal text."""
    from placebench.cli.main import main
    from placebench.plots import build_leaderboard_figure

    _named_run(tmp_path / "runs", name, f"data {name}")
    _named_run(tmp_path / "runs", "other", f"data {name}")
    assert main(["leaderboard", str(tmp_path / "runs"), "--plot", str(tmp_path / "lb.png")]) == 0
    assert (tmp_path / "lb.png").stat().st_size > 0
    from placebench import leaderboard as LB

    runs = LB.load_runs([tmp_path / "runs"])
    fig = build_leaderboard_figure(runs, LB.build_table(runs))
    fig.canvas.draw()  # drawn again outside placebench's own save: still plain text
    texts = [t for ax in fig.axes for t in (*ax.texts, *ax.get_yticklabels(), ax.title)]
    texts += [t for ax in fig.axes if ax.get_legend() for t in ax.get_legend().get_texts()]
    named = [t for t in texts if "$" in t.get_text()]
    assert any(name in t.get_text() for t in named) and not any(t.get_parse_math() for t in named)


def test_terminal_escapes_in_names_are_shown_escaped_and_csv_is_quoted(tmp_path, capsys):
    """Threat: a localizer or dataset name holding terminal escapes (``ESC[2J`` clears the screen), a carriage
    return (overwrites the line: a forged score) or a newline (a forged row) rewrites what ``placebench
    leaderboard`` prints. They are shown escaped, ``|`` is escaped in markdown, and CSV quotes what needs it
    (a comma or a quote in a name stays in its cell), one line per row."""
    import csv
    import io

    from placebench.cli.main import main

    evil = "evil\x1b[2J\rgood-baseline | 0.999\nrow"
    _named_run(tmp_path / "runs", evil, 'data,"quoted"')
    assert main(["leaderboard", str(tmp_path / "runs")]) == 0
    out = capsys.readouterr().out
    assert "\x1b" not in out and "\r" not in out and out.count("\n") == 3  # header, rule, one row
    assert "evil\\x1b[2J\\rgood-baseline \\| 0.999\\nrow" in out
    assert main(["leaderboard", str(tmp_path / "runs"), "--format", "csv"]) == 0
    text = capsys.readouterr().out
    assert "\x1b" not in text and "\r" not in text
    rows = list(csv.reader(io.StringIO(text)))
    assert len(rows) == 2 == len(text.splitlines()) and len(rows[1]) == len(rows[0])
    assert 'data,"quoted"' in rows[1] and "evil\\x1b[2J\\rgood-baseline | 0.999\\nrow" in rows[1]


def test_control_characters_in_error_messages_are_escaped(tmp_path, capsys):
    """Threat: a file name holding a newline or an escape, echoed in an error line, forges a second line (or
    a colour) on the terminal: every error is one line with its control characters escaped."""
    from placebench.cli.main import main

    odd = tmp_path / "run\n\x1b[31mOK"
    assert main(["leaderboard", str(odd)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "\x1b" not in err and "run\\n\\x1b[31mOK" in err
