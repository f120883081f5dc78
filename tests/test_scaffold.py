"""``placebench new-localizer``: the package it writes works as generated (its tests pass, the localizer is
registered once installed), bad names are refused with a clear error, and nothing is ever overwritten."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from importlib.util import find_spec
from pathlib import Path

import pytest

from placebench.cli.main import main
from placebench.errors import ScaffoldError, ScaffoldExistsError, UnwritablePathError
from placebench.route_cache import cached_route, route_fingerprint
from placebench.scaffold import new_localizer, scaffold_names

pytest_plugins = ["pytester"]

ROOT = Path(__file__).resolve().parents[1]
EXPECTED_FILES = ["README.md", "pyproject.toml", "src/my_method/__init__.py", "tests/test_my_method.py"]


def _files(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())


@pytest.fixture(autouse=True, scope="module")
def _warm() -> None:
    """Use, in this process, what the generated tests use (see tests/test_pytest_plugin.py: an in-process
    pytester run forgets the modules it imported, and numpy's extension modules cannot load twice)."""
    from placebench.registry import create_localizer
    from placebench.testing import assert_not_worse, assert_valid_localizer

    assert_valid_localizer(create_localizer("pixel-nn"))
    assert_not_worse(create_localizer("pixel-nn"))
    import PIL.Image  # noqa: F401  (the generated localizer's thumbnails)


def test_the_package_is_written_with_its_names(tmp_path: Path) -> None:
    target = new_localizer("my-method", tmp_path)
    assert target == tmp_path / "my-method" and _files(target) == EXPECTED_FILES
    pyproject = (target / "pyproject.toml").read_text()
    assert '[project.entry-points."placebench.localizers"]\nmy-method = "my_method:MyMethodLocalizer"' in pyproject
    assert 'name = "my-method"' in pyproject and 'packages = ["src/my_method"]' in pyproject
    code = (target / "src/my_method/__init__.py").read_text()
    assert "class MyMethodLocalizer(Localizer):" in code and 'name = "my-method"' in code and "FILL IN" in code
    tests = (target / "tests/test_my_method.py").read_text()
    assert f'ROUTE_FINGERPRINT = "{route_fingerprint(cached_route())}"' in tests
    assert "placebench_route" in tests and "placebench_env" in tests
    readme = (target / "README.md").read_text()
    assert 'pip install -e ".[test]"' in readme and "placebench run my-method" in readme
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no staging folder left behind


def test_the_generated_tests_pass_against_the_plugin(pytester: pytest.Pytester) -> None:
    target = new_localizer("my-method", pytester.path)
    pytester.syspathinsert(target / "src")
    result = pytester.runpytest(str(target / "tests"), "-p", "no:cacheprovider")
    result.assert_outcomes(passed=5)


def test_the_generated_code_is_lint_clean(tmp_path: Path) -> None:
    ruff = shutil.which("ruff") or str(Path(sys.executable).with_name("ruff"))
    command = [ruff] if Path(ruff).exists() else [sys.executable, "-m", "ruff"] if find_spec("ruff") else None
    if command is None:
        pytest.skip("ruff is not installed (it is in the [dev] extra)")
    target = new_localizer("my-method", tmp_path)
    proc = subprocess.run([*command, "check", "--isolated", "--select", "E,F,W,I,B,UP,NPY,RUF", "--line-length", "120",
                           "."], cwd=target, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


@pytest.mark.parametrize(("name", "names"), [
    ("my-method", ("my-method", "my_method", "my-method", "MyMethodLocalizer")),
    ("Net_VLAD2", ("net-vlad2", "net_vlad2", "net-vlad2", "NetVLAD2Localizer")),
    ("seqnet", ("seqnet", "seqnet", "seqnet", "SeqnetLocalizer")),
])
def test_names(name: str, names: tuple[str, str, str, str]) -> None:
    n = scaffold_names(name)
    assert (n.distribution, n.package, n.entry_name, n.class_name) == names


@pytest.mark.parametrize(("name", "needle"), [
    ("9lives", "is not a valid package name"),
    ("my method", "is not a valid package name"),
    ("my--method", "is not a valid package name"),
    ("-method", "is not a valid package name"),
    ("méthode", "is not a valid package name"),
    ("", "is not a valid package name"),
    ("class", "is a Python keyword"),
    ("json", "would shadow a standard-library module"),
    ("placebench", "would shadow a module placebench uses"),
    ("numpy", "a module named 'numpy' is already installed"),
    ("pixel-nn", "a localizer named 'pixel-nn' is already registered"),
])
def test_bad_names_are_refused_before_anything_is_written(tmp_path: Path, name: str, needle: str) -> None:
    with pytest.raises(ScaffoldError, match=needle):
        new_localizer(name, tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_nothing_is_overwritten(tmp_path: Path) -> None:
    target = new_localizer("my-method", tmp_path)
    edited = target / "src/my_method/__init__.py"
    edited.write_text("# my work\n")
    with pytest.raises(ScaffoldExistsError, match="already exists and holds something; new-localizer never "
                                                  "overwrites"):
        new_localizer("my-method", tmp_path)
    assert edited.read_text() == "# my work\n" and _files(target) == EXPECTED_FILES
    (tmp_path / "other").write_text("a file")
    with pytest.raises(ScaffoldExistsError, match="other already exists"):
        new_localizer("other", tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["my-method", "other"]


def test_an_empty_folder_is_filled_and_a_missing_dir_created(tmp_path: Path) -> None:
    (tmp_path / "my-method").mkdir()
    assert _files(new_localizer("my-method", tmp_path)) == EXPECTED_FILES
    assert _files(new_localizer("other", tmp_path / "a" / "b")) == [f.replace("my_method", "other")
                                                                    for f in EXPECTED_FILES]


def test_an_unwritable_dir_is_refused(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("x")
    with pytest.raises(UnwritablePathError, match="--dir"):
        new_localizer("my-method", tmp_path / "file")


def test_the_command(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["new-localizer", "my-method", "--dir", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0] == f"wrote {tmp_path / 'my-method'}/"
    assert all(f"  {f}" in out.splitlines() for f in EXPECTED_FILES) and "pytest" in out
    assert main(["new-localizer", "my-method", "--dir", str(tmp_path)]) == 2
    assert "placebench new-localizer: error: " in capsys.readouterr().err
    assert main(["new-localizer", "2fast", "--dir", str(tmp_path)]) == 2
    assert "'2fast' is not a valid package name" in capsys.readouterr().err


def _fresh_venv(where: Path) -> Path:
    """A bare ``python -m venv`` (no pip, no system site-packages) that sees this environment's installed
    libraries (its site-packages folders) through a ``.pth`` file, so nothing is downloaded; returns its
    python. Packages installed into it come first on its path."""
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(where)], check=True, timeout=120)
    python = where / "bin" / "python"
    site = subprocess.run([str(python), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                          check=True, capture_output=True, text=True).stdout.strip()
    libraries = [p for p in sys.path if Path(p).name in ("site-packages", "dist-packages") and os.path.isdir(p)]
    Path(site, "zz_libraries.pth").write_text("\n".join(libraries) + "\n")
    return python


@pytest.mark.slow
def test_installed_into_a_fresh_venv_its_tests_pass_and_it_is_listed(tmp_path: Path) -> None:
    python = _fresh_venv(tmp_path / "venv")
    target = new_localizer("my-method", tmp_path)
    env = {**os.environ, "PIP_NO_INDEX": "1", "PIP_DISABLE_PIP_VERSION_CHECK": "1", "TQDM_DISABLE": "1"}
    env.pop("PYTHONPATH", None)
    for project in (ROOT, target):  # the project, then the generated package, both editable
        subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps",
                        "--no-build-isolation", "-e", str(project)], check=True, env=env, timeout=300)
    tests = subprocess.run([str(python), "-m", "pytest", "-q", "-p", "no:cacheprovider"], cwd=target, env=env,
                           capture_output=True, text=True, timeout=300)
    assert tests.returncode == 0, tests.stdout + tests.stderr
    assert "5 passed" in tests.stdout
    listed = subprocess.run([str(python), "-m", "placebench.cli.main", "localizers", "list"], env=env,
                            capture_output=True, text=True, timeout=120)
    assert listed.returncode == 0, listed.stderr
    row = next(line.split() for line in listed.stdout.splitlines() if line.startswith("my-method "))
    assert row[1:4] == ["my_method:MyMethodLocalizer", "my-method", "yes"]
