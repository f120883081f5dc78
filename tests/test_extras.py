"""A plugin that needs a package not installed here (torch, on a lean install) says in one line what to install.

The test installs a tiny distribution into ``tmp_path`` (modules + ``*.dist-info`` with ``METADATA`` and
``entry_points.txt``, what ``pip install`` leaves) whose entry points declare an extra, ``[heavy]``, needing a
distribution that does not exist; its modules import a module that does not exist, as the torch localizers
import torch. The real wheel without torch is checked end to end by ``.ci/lean_core_check.sh``.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from placebench.cli.main import build_parser, main
from placebench.errors import LocalizerError, MissingDependencyError
from placebench.registry import create_localizer, localizer_entries

ABSENT = "placebench-absent-dependency-xyz"
HINT = "pip install 'needy-plugin[heavy]'"

METADATA = f"""Metadata-Version: 2.1
Name: needy-plugin
Version: 0.1
Provides-Extra: heavy
Provides-Extra: all
Provides-Extra: newer
Provides-Extra: fast
Requires-Dist: numpy
Requires-Dist: {ABSENT}>=1; extra == "heavy"
Requires-Dist: needy-plugin[heavy]; extra == "all"
Requires-Dist: numpy>=999; extra == "newer"
Requires-Dist: numba>=999; extra == "fast"
Requires-Dist: llvmlite>=999; extra == "fast"
"""

ENTRY_POINTS = """[placebench.localizers]
needy = needy_plugin.loc:Needy [heavy]
needy-all = needy_plugin.loc:Needy [all]
needy-newer = needy_plugin.loc:Needy [newer]
needy-undeclared = needy_plugin.loc:Needy
needy-fast = needy_plugin.loc:Needy [fast]
gone = needy_plugin.no_such_module:Gone [heavy]

[placebench.commands]
needy-lazy = needy_plugin.lazy_cmd [heavy]
needy-eager = needy_plugin.eager_cmd [heavy]
"""

LAZY_CMD = '''
def add_parser(subparsers):
    p = subparsers.add_parser("needy-lazy", help="a command that imports its heavy dependency when run")
    stage = p.add_subparsers(dest="stage", required=True).add_parser("go")
    stage.add_argument("--n", type=int, default=1)

    def run(args):
        import placebench_absent_dependency_xyz  # noqa: F401
        return 0

    stage.set_defaults(func=run)
    return p
'''


@pytest.fixture
def needy_plugin(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    site = tmp_path / "site-packages"
    pkg = site / "needy_plugin"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "loc.py").write_text("import placebench_absent_dependency_xyz\n\n\nclass Needy:\n    pass\n")
    (pkg / "lazy_cmd.py").write_text(LAZY_CMD)
    (pkg / "eager_cmd.py").write_text("import placebench_absent_dependency_xyz\n\n\ndef add_parser(sub):\n    pass\n")
    info = site / "needy_plugin-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(METADATA)
    (info / "entry_points.txt").write_text(ENTRY_POINTS)
    (info / "RECORD").write_text("")
    monkeypatch.syspath_prepend(str(site))
    return site


def test_a_localizer_needing_a_missing_extra_says_what_to_install(needy_plugin: Path) -> None:
    with pytest.raises(MissingDependencyError) as err:
        create_localizer("needy")
    assert str(err.value) == f"localizer 'needy' needs {ABSENT}: {HINT}"
    assert isinstance(err.value, ModuleNotFoundError)  # `except ImportError` keeps working
    with pytest.raises(MissingDependencyError, match=rf"needs {ABSENT}: pip install 'needy-plugin\[all\]'"):
        create_localizer("needy-all")  # an extra that pulls another extra of its own distribution


def test_without_declared_extras_the_missing_module_is_named(needy_plugin: Path) -> None:
    with pytest.raises(MissingDependencyError) as err:
        create_localizer("needy-undeclared")
    msg = str(err.value)
    assert msg.startswith("localizer 'needy-undeclared' needs placebench_absent_dependency_xyz ")
    assert "install the package that provides 'placebench_absent_dependency_xyz'" in msg


def test_a_missing_own_module_is_a_broken_plugin_not_a_missing_dependency(needy_plugin: Path) -> None:
    with pytest.raises(LocalizerError, match=r"'gone'.*names a module that is not installed") as err:
        create_localizer("gone")
    assert not isinstance(err.value, MissingDependencyError)


def test_localizers_list_marks_the_unavailable_ones_without_importing(needy_plugin: Path,
                                                                      capsys: pytest.CaptureFixture[str]) -> None:
    import sys

    assert main(["localizers", "list"]) == 0
    rows = {line.split()[0]: line for line in capsys.readouterr().out.splitlines()[2:]}
    assert rows["needy"].endswith(f"no: needs {ABSENT} ({HINT})")
    assert rows["needy-newer"].split("no: needs ")[1].startswith("numpy>=999 (found ")
    assert rows["pixel-nn"].endswith("yes") and rows["needy-undeclared"].endswith("yes")
    # numba and llvmlite only speed a plugin up (the exact index falls back to numpy): never "needs numba"
    assert rows["needy-fast"].endswith("yes")
    assert "needy_plugin.loc" not in sys.modules  # nothing was imported to decide
    entry = next(e for e in localizer_entries() if e.name == "needy")
    assert entry.target == "needy_plugin.loc:Needy" and entry.missing() == [ABSENT]


def test_run_of_such_a_localizer_fails_in_one_line(needy_plugin: Path, tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    rc = main(["run", "needy", "--out", str(tmp_path / "out"), "--env-arg", "num_frames=12", "--no-progress"])
    err = capsys.readouterr().err
    assert rc != 0 and err.count("\n") == 1 and f"localizer 'needy' needs {ABSENT}: {HINT}" in err
    assert "Traceback" not in err


def test_plugin_commands_stay_listed_and_say_what_to_install(needy_plugin: Path,
                                                             capsys: pytest.CaptureFixture[str]) -> None:
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    assert {"needy-lazy", "needy-eager"} <= set(sub.choices)
    assert "unavailable" in parser.format_help()  # needy-eager's help says so
    for argv in (["needy-lazy", "go", "--n", "2"], ["needy-eager"], ["needy-eager", "anything", "--at", "all"]):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and f"command '{argv[0]}' needs {ABSENT}: {HINT}" in err, err
