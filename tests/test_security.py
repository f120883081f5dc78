"""Threats from files and names other people made (issue 21): each test is one threat placebench refuses.

A benchmark reads downloaded datasets, sweep specs copied from a paper's repository, reports sent by others.
None of them may run code, hang the reader, exhaust its memory or rewrite the terminal. The payloads here are
built so that nothing dangerous runs even on code that fails the test: a "code execution" payload calls
``open(marker, "w")`` (a real attack would name ``os.system``), so the proof it ran is a marker file.
"""

from __future__ import annotations

import pickle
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
