"""The renamed modules of issue 23: each old import path still works, warns, and gives the very same objects;
nothing in the repository itself still imports an old name; ``placebench.leaderboard`` is always the function."""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

import placebench
from placebench.deprecation import MOVED

ROOT = Path(__file__).resolve().parents[1]
FILE_ALIASES = {old: new for old, new in MOVED.items() if old != "placebench.leaderboard"}


@pytest.mark.parametrize("old", sorted(FILE_ALIASES))
def test_an_old_module_path_warns_and_is_the_new_module(old: str, monkeypatch: pytest.MonkeyPatch) -> None:
    new = FILE_ALIASES[old]
    if new.startswith("baselines.training"):
        pytest.importorskip("torch")
    target = importlib.import_module(new)
    monkeypatch.delitem(sys.modules, old, raising=False)  # as in a fresh interpreter; restored afterwards
    with pytest.warns(DeprecationWarning, match=rf"{re.escape(old)} is deprecated: it was renamed {re.escape(new)}"):
        module = importlib.import_module(old)
    assert module is target
    public = getattr(target, "__all__", None) or [n for n in vars(target) if not n.startswith("_")]
    name = sorted(public)[0]
    assert getattr(module, name) is getattr(target, name)


def test_the_old_leaderboard_module_path_warns_and_forwards_to_leaderboard_table() -> None:
    from placebench import leaderboard_table

    with pytest.warns(DeprecationWarning, match="placebench.leaderboard is deprecated"):
        from placebench.leaderboard import build_table  # the deprecated path under test
    assert build_table is leaderboard_table.build_table
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a name the module never had: an AttributeError, and no warning
        with pytest.raises(AttributeError, match=re.escape("'placebench.leaderboard' has no attribute 'no_such_name'")):
            sys.modules["placebench.leaderboard"].no_such_name  # noqa: B018


def test_placebench_leaderboard_is_the_function_whatever_was_imported_first() -> None:
    code = ("import inspect, pickle, sys, placebench.leaderboard, placebench.leaderboard_table, types, placebench; "
            "from placebench import leaderboard; "
            "assert leaderboard is placebench.leaderboard and callable(leaderboard); "
            "assert leaderboard.__wrapped__ is placebench.leaderboard_table.leaderboard; "
            "assert inspect.signature(leaderboard) == inspect.signature(placebench.leaderboard_table.leaderboard); "
            "assert pickle.loads(pickle.dumps(leaderboard)) is leaderboard; "
            "assert type(sys.modules['placebench.leaderboard_table']) is types.ModuleType")
    proc = subprocess.run([sys.executable, "-W", "error::DeprecationWarning", "-c", code],
                          capture_output=True, text=True, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr


def test_the_function_answers_the_old_modules_attributes_with_a_warning(tmp_path: Path) -> None:
    from placebench import leaderboard_table
    from placebench.errors import ReportError

    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a call is the function's own: no warning
        with pytest.raises(ReportError, match="no report"):
            placebench.leaderboard([tmp_path])
    with pytest.warns(DeprecationWarning, match="placebench.leaderboard is deprecated"):
        assert placebench.leaderboard.build_table is leaderboard_table.build_table
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert placebench.leaderboard.__name__ == "leaderboard" and "ranked" in placebench.leaderboard.__doc__
        with pytest.raises(AttributeError):
            placebench.leaderboard.no_such_name  # noqa: B018


def test_check_localizer_and_create_localizer_are_public_api() -> None:
    from placebench.registry import create_localizer
    from placebench.testing import check_localizer

    assert {"check_localizer", "create_localizer"} <= set(placebench.__all__)
    assert placebench.check_localizer is check_localizer
    assert placebench.create_localizer is create_localizer
    assert type(placebench.create_localizer("random")).__name__ == "RandomLocalizer"


def _old_name_imports(text: str) -> list[str]:
    found = []
    for old in MOVED:
        parent, _, leaf = old.rpartition(".")
        patterns = [rf"^\s*(?:from|import)\s+{re.escape(old)}\b(?![_.])"]
        if old in FILE_ALIASES:  # ``from placebench import leaderboard`` is the function, not the old module
            patterns.append(rf"^\s*from\s+{re.escape(parent)}\s+import\s+(?:\(\s*)?{leaf}\b(?!_)")
        found += [old for p in patterns if re.search(p, text, flags=re.M)]
    return found


def test_no_code_in_the_repository_imports_an_old_name() -> None:
    shims = {ROOT / (old.replace(".", "/") + ".py") for old in FILE_ALIASES}
    offenders = {}
    for folder in ("placebench", "baselines", "benchmarks", "tests"):
        for path in (ROOT / folder).rglob("*.py"):
            if path in shims or path == Path(__file__).resolve():
                continue
            hits = _old_name_imports(path.read_text(encoding="utf-8"))
            if hits:
                offenders[str(path.relative_to(ROOT))] = hits
    assert not offenders


def test_the_import_scan_finds_old_names() -> None:  # the test above cannot pass vacuously
    assert _old_name_imports("from placebench.threads import thread_info\n") == ["placebench.threads"]
    assert _old_name_imports("    from placebench import arguments\n") == ["placebench.arguments"]
    assert _old_name_imports("from placebench.leaderboard import build_table\n") == ["placebench.leaderboard"]
    assert _old_name_imports("from placebench.leaderboard_table import build_table\n") == []
    assert _old_name_imports("from placebench import leaderboard\n") == []  # the function
    assert _old_name_imports("import placebench.env.render\n") == ["placebench.env.render"]
