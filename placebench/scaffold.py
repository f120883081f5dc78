"""``placebench new-localizer NAME``: write a ready package for a new localizer, its tests included.

The package is made from the templates in ``placebench/templates/localizer`` (package data,
:class:`string.Template` placeholders) and holds: ``pyproject.toml`` (the ``placebench.localizers`` entry
point), ``src/<package>/__init__.py`` (a working minimal localizer whose docstrings say what to fill in),
``tests/test_<package>.py`` (the pytest plugin's fixtures and the :mod:`placebench.testing` assertions,
with the default route's fingerprint pinned) and a ``README.md`` with the commands.

Nothing is ever overwritten: the files are written into a staging folder beside the target and moved into
place with one ``rename``, which fails rather than replace a folder that holds anything; a target that
already holds something is refused before any work (:class:`~placebench.errors.ScaffoldExistsError`).
"""

from __future__ import annotations

import keyword
import os
import re
import shutil
import sys
import uuid
from dataclasses import dataclass
from importlib import resources
from importlib.util import find_spec
from pathlib import Path
from string import Template

from placebench.errors import ScaffoldError, ScaffoldExistsError

__all__ = ["FILES", "ScaffoldNames", "new_localizer", "scaffold_names"]

#: output path (relative to the package folder, ``{package}`` filled in) -> template file name
FILES: dict[str, str] = {
    "pyproject.toml": "pyproject.toml.tmpl",
    "README.md": "README.md.tmpl",
    "src/{package}/__init__.py": "__init__.py.tmpl",
    "tests/test_{package}.py": "test_localizer.py.tmpl",
}

#: letters and digits, words joined by one "-" or "_", starting with a letter (PEP 508 names, narrowed so
#: that the import name is an identifier)
_NAME = re.compile(r"[A-Za-z][A-Za-z0-9]*(?:[-_][A-Za-z0-9]+)*")
#: import names a new package must not take: they would shadow placebench, its baselines or test tooling
_RESERVED = frozenset({"placebench", "baselines", "tests", "test", "conftest", "src", "pytest"})


@dataclass(frozen=True)
class ScaffoldNames:
    """The names one NAME gives: ``distribution`` (pyproject ``name``, the folder), ``package`` (import
    name), ``entry_name`` (the localizer's registered name) and ``class_name``."""

    distribution: str
    package: str
    entry_name: str
    class_name: str


def scaffold_names(name: str) -> ScaffoldNames:
    """The names of a new localizer package, or :class:`ScaffoldError` saying why ``name`` cannot be one.

    ``name`` is letters and digits, words joined by ``-`` or ``_``, starting with a letter (``my-method``,
    ``netvlad2``). Its import name (lower case, ``-`` -> ``_``) must not be a Python keyword, a standard
    library module, placebench's own or a module already installed here; its localizer name must not be
    registered already.
    """
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ScaffoldError(f"{name!r} is not a valid package name: use letters and digits, words joined by '-' "
                            f"or '_', starting with a letter (e.g. 'my-method')")
    package = name.lower().replace("-", "_")
    entry_name = name.lower().replace("_", "-")
    if keyword.iskeyword(package) or keyword.issoftkeyword(package):
        raise ScaffoldError(f"{name!r}: its import name {package!r} is a Python keyword; pick another name")
    if package in sys.stdlib_module_names or package in _RESERVED:
        what = "a standard-library module" if package in sys.stdlib_module_names else "a module placebench uses"
        raise ScaffoldError(f"{name!r}: its import name {package!r} would shadow {what}; pick another name")
    try:
        spec = find_spec(package)
    except (ImportError, ValueError):  # a module of that name is loaded or importable, if oddly
        spec = True
    if spec is not None:
        where = getattr(spec, "origin", None) or "importable here"
        raise ScaffoldError(f"{name!r}: a module named {package!r} is already installed here ({where}); pick "
                            "another name")
    from placebench.registry import available_localizers

    if entry_name in available_localizers():
        raise ScaffoldError(f"{name!r}: a localizer named {entry_name!r} is already registered "
                            "(placebench localizers list); pick another name")
    class_name = "".join(part[:1].upper() + part[1:] for part in re.split(r"[-_]", name)) + "Localizer"
    return ScaffoldNames(distribution=entry_name, package=package, entry_name=entry_name, class_name=class_name)


def _placeholders(names: ScaffoldNames) -> dict[str, str]:
    from packaging.version import Version

    from placebench import __version__
    from placebench.route_cache import cached_route, route_fingerprint

    return {"distribution": names.distribution, "package": names.package, "entry_name": names.entry_name,
            "class_name": names.class_name, "placebench_version": Version(__version__).base_version,
            "fingerprint": route_fingerprint(cached_route())}


def _render(names: ScaffoldNames) -> dict[str, str]:
    """Output path -> file text for every file of :data:`FILES`."""
    values = _placeholders(names)
    folder = resources.files("placebench.templates") / "localizer"
    return {path.format(package=names.package): Template((folder / template).read_text(encoding="utf-8"))
            .substitute(values) for path, template in FILES.items()}


def _refuse_existing(target: Path) -> None:
    if target.is_dir() and not any(target.iterdir()):
        return  # an empty folder: nothing to overwrite
    if target.exists() or target.is_symlink():
        raise ScaffoldExistsError(f"{target} already exists and holds something; new-localizer never overwrites "
                                  "(pick another --dir or name, or move it away)")


def new_localizer(name: str, directory: str | os.PathLike[str] = ".") -> Path:
    """Write the package for localizer ``name`` to ``directory/<distribution>`` and return that folder.

    Raises :class:`ScaffoldError` for a bad name, :class:`ScaffoldExistsError` when the folder exists and
    is not empty, :class:`~placebench.errors.UnwritablePathError` when ``directory`` cannot be written; on
    any error nothing is left behind.
    """
    from placebench.atomic import check_writable_target

    names = scaffold_names(name)
    parent = check_writable_target(directory, directory=True, what="--dir")
    target = parent / names.distribution
    _refuse_existing(target)
    files = _render(names)
    parent.mkdir(parents=True, exist_ok=True)
    staging = parent / f".{names.distribution}.staging-{uuid.uuid4().hex}"
    staging.mkdir()
    try:
        for rel, text in files.items():
            path = staging / rel
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(text, encoding="utf-8")
        try:
            os.rename(staging, target)  # atomic; refuses a target that gained content meanwhile
        except OSError as exc:
            raise ScaffoldExistsError(f"{target} appeared while the package was being written; nothing was "
                                      f"overwritten ({exc.strerror})") from exc
    finally:
        if staging.exists():
            shutil.rmtree(staging, ignore_errors=True)
    return target
