"""What a plugin needs beyond the core: the extras an entry point declares, and whether they are installed.

An entry point may name the extras of its distribution that it needs, the standard way
(``unified = "baselines.unified.localizer:UnifiedLocalizer [torch]"``); the built-in torch localizers and the
``train`` / ``reproduce`` commands do. :func:`missing_requirements` reads the distribution's metadata (never
imports the plugin) and returns the requirements of those extras that are not installed or not of a matching
version, so ``placebench localizers list`` can mark a localizer unavailable without loading torch, and
:func:`missing_module_error` turns a plugin's failure on a missing module into one line saying what to
install (:class:`~placebench.errors.MissingDependencyError`).
"""

from __future__ import annotations

from importlib.metadata import Distribution, EntryPoint, PackageNotFoundError, distribution

from packaging.requirements import InvalidRequirement, Requirement
from packaging.utils import canonicalize_name

from placebench.errors import MissingDependencyError

__all__ = ["ACCELERATORS", "entry_point_extras", "install_hint", "is_missing_dependency", "missing_module_error",
           "missing_requirements"]


def entry_point_extras(ep: EntryPoint) -> list[str]:
    """The extras ``ep`` declares (``module:attr [a, b]`` -> ``["a", "b"]``), ``[]`` when none."""
    return list(getattr(ep, "extras", None) or [])


def _dist_of(ep: EntryPoint) -> Distribution | None:
    return getattr(ep, "dist", None)


def install_hint(ep: EntryPoint) -> str:
    """``pip install 'dist[extra,...]'`` for ``ep``'s declared extras, or ``""`` when it declares none."""
    dist, extras = _dist_of(ep), entry_point_extras(ep)
    if dist is None or not extras:
        return ""
    return f"pip install '{dist.metadata['Name']}[{','.join(extras)}]'"


#: Distributions an extra lists that only make its plugins faster: the plugins run without them, with the same
#: answers (numba and its llvmlite: the exact index's compiled re-rank, which falls back to numpy's sum), so
#: they never mark a plugin unavailable; installing the extra still brings them.
ACCELERATORS: frozenset[str] = frozenset({"numba", "llvmlite"})


def _installed_version(name: str) -> str | None:
    try:
        return distribution(name).version
    except PackageNotFoundError:
        return None


def _extra_requirements(dist: Distribution, extra: str, seen: set[tuple[str, str]]) -> list[Requirement]:
    """The requirements ``dist[extra]`` adds, following ``dist[other]`` self-references (``lite0`` -> ``torch``)."""
    own = canonicalize_name(dist.metadata["Name"])
    if (own, extra) in seen:
        return []
    seen.add((own, extra))
    out: list[Requirement] = []
    for line in dist.requires or []:
        try:
            req = Requirement(line)
        except InvalidRequirement:  # a malformed line in someone else's metadata is not ours to judge
            continue
        if req.marker is None or not req.marker.evaluate({"extra": extra}):
            continue  # a core requirement (no marker) is pip's business, already satisfied or not
        if canonicalize_name(req.name) == own:
            for sub in sorted(req.extras):
                out += _extra_requirements(dist, sub, seen)
        else:
            out.append(req)
    return out


def missing_requirements(ep: EntryPoint) -> list[str]:
    """The requirements of ``ep``'s declared extras that are not installed (``"torch"``) or of another version
    (``"torch>=2.1 (found 2.0.1)"``), :data:`ACCELERATORS` aside; ``[]`` when all are there or it declares none.
    Imports nothing."""
    dist = _dist_of(ep)
    if dist is None:
        return []
    seen: set[tuple[str, str]] = set()
    missing = []
    for extra in entry_point_extras(ep):
        for req in _extra_requirements(dist, extra, seen):
            if canonicalize_name(req.name) in ACCELERATORS:
                continue
            found = _installed_version(req.name)
            if found is None:
                missing.append(req.name)
            elif req.specifier and not req.specifier.contains(found, prereleases=True):
                missing.append(f"{req.name}{req.specifier} (found {found})")
    return list(dict.fromkeys(missing))


def is_missing_dependency(ep: EntryPoint, exc: ModuleNotFoundError) -> bool:
    """Whether ``exc`` is a dependency of ``ep`` missing (``torch``), not ``ep``'s own module (a broken plugin)."""
    own = ep.module
    return bool(exc.name) and not (own == exc.name or own.startswith(f"{exc.name}."))


def missing_module_error(what: str, ep: EntryPoint, exc: ModuleNotFoundError) -> MissingDependencyError:
    """The one-line error for ``ep`` (``what``: "localizer 'unified'") failing on a missing module.

    When requirements of its declared extras are missing, they are what the message names
    (``localizer 'unified' needs torch, torchvision: pip install 'placebench[torch]'``); otherwise the
    module itself, and the extras' install line if any.
    """
    missing = missing_requirements(ep)
    if missing:
        return MissingDependencyError(f"{what} needs {', '.join(missing)}: {install_hint(ep)}",
                                      name=missing[0].split()[0])
    module = (exc.name or "?").split(".")[0]
    hint = install_hint(ep) or f"install the package that provides {module!r}"
    return MissingDependencyError(f"{what} needs {module} (entry point {ep.value!r}: No module named "
                                  f"{exc.name!r}): {hint}", name=module)
