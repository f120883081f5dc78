"""The localizer registry: localizers are found by name through the entry-point group ``placebench.localizers``.

A package registers a localizer by naming its class (or any factory returning a localizer) in its
``pyproject.toml``; the built-in baselines register exactly this way::

    [project.entry-points."placebench.localizers"]
    pixel-nn = "baselines.sanity:PixelNNLocalizer"

Nothing is imported until a localizer is asked for by name, so listing the names never loads torch. An entry
point may name the extras it needs (``unified = "baselines.unified.localizer:UnifiedLocalizer [torch]"``):
:meth:`LocalizerEntry.missing` reads them from the metadata, and a localizer whose import fails on a missing
module raises :class:`~placebench.errors.MissingDependencyError` saying what to install
(``localizer 'unified' needs torch: pip install 'placebench[torch]'``), never a bare ``ModuleNotFoundError``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points
from typing import Any

from placebench.errors import LocalizerError, MissingDependencyError, PlacebenchError, UnknownNameError
from placebench.extras import install_hint, is_missing_dependency, missing_module_error, missing_requirements

GROUP = "placebench.localizers"

__all__ = ["GROUP", "LocalizerEntry", "available_localizers", "create_localizer", "localizer_entries",
           "localizer_factory"]


@dataclass(frozen=True)
class LocalizerEntry:
    """One registered localizer: its name, the ``module:attribute`` it points to, and the distribution."""

    name: str
    target: str
    distribution: str | None

    def load(self) -> Any:
        """Import and return the factory (usually the localizer class); :class:`MissingDependencyError` when
        its module needs a package that is not installed, :class:`LocalizerError` when it fails otherwise."""
        return _load(self.name, _entry_points()[self.name])

    def missing(self) -> list[str]:
        """The requirements of the extras this entry point declares that are not installed (imports nothing)."""
        return missing_requirements(_entry_points()[self.name])

    def install_hint(self) -> str:
        """``pip install 'dist[extra]'`` for the extras it declares, ``""`` when none."""
        return install_hint(_entry_points()[self.name])

    def summary(self) -> str:
        """The first line of the factory's docstring (imports its module)."""
        doc = getattr(self.load(), "__doc__", None) or ""
        return doc.strip().splitlines()[0] if doc.strip() else ""


def _entry_points() -> dict[str, EntryPoint]:
    eps: dict[str, EntryPoint] = {}
    for ep in entry_points(group=GROUP):
        eps.setdefault(ep.name, ep)  # the first distribution to claim a name wins, consistently
    return eps


def _load(name: str, ep: EntryPoint) -> Any:
    try:
        return ep.load()
    except MissingDependencyError:
        raise
    except ModuleNotFoundError as exc:
        if not is_missing_dependency(ep, exc):  # its own module is not there: a broken install
            raise LocalizerError(f"localizer {name!r}: its entry point {ep.value!r} names a module that is not "
                                 f"installed ({exc})") from exc
        raise missing_module_error(f"localizer {name!r}", ep, exc) from exc
    except Exception as exc:  # a plugin's import-time bug: one line naming it, the cause chained
        raise LocalizerError(f"localizer {name!r} (entry point {ep.value!r}) failed to import: "
                             f"{type(exc).__name__}: {exc}") from exc


def _target(ep: EntryPoint) -> str:
    """``module:attr`` without the ``[extras]`` suffix."""
    return f"{ep.module}:{ep.attr}" if ep.attr else ep.module


def localizer_entries() -> list[LocalizerEntry]:
    """Every registered localizer, sorted by name (nothing is imported)."""
    out = []
    for name, ep in sorted(_entry_points().items()):
        dist = getattr(getattr(ep, "dist", None), "name", None)
        out.append(LocalizerEntry(name=name, target=_target(ep), distribution=dist))
    return out


def available_localizers() -> list[str]:
    """The registered localizer names, sorted."""
    return sorted(_entry_points())


def localizer_factory(name: str) -> Any:
    """The class or factory registered under ``name``; :class:`UnknownNameError` lists the known names,
    :class:`MissingDependencyError` says what to install when its module needs a package that is not here."""
    eps = _entry_points()
    if name not in eps:
        raise UnknownNameError("localizer", name, sorted(eps))
    return _load(name, eps[name])


def check_arguments(name: str, factory: Any, kwargs: Mapping[str, Any]) -> None:
    """:class:`LocalizerError` naming localizer ``name`` and its parameters when ``factory``'s signature does not
    take ``kwargs`` (checked without calling it; a factory without a signature is left to the call)."""
    import inspect

    try:
        signature = inspect.signature(factory)
    except (TypeError, ValueError):  # some builtins have no signature: let the call decide
        return
    try:
        signature.bind(**kwargs)
    except TypeError as exc:
        params = [p for p in signature.parameters if p not in ("self", "args", "kwargs")]
        raise LocalizerError(f"localizer {name!r} does not accept the arguments {sorted(kwargs)}: {exc}; "
                             f"its parameters: {', '.join(params) or '(none)'}") from exc


def create_localizer(name: str, **kwargs: Any) -> Any:
    """A new localizer: ``localizer_factory(name)(**kwargs)``.

    Raises :class:`UnknownNameError` for an unregistered name, :class:`MissingDependencyError` when it needs
    a package that is not installed (``pip install 'placebench[torch]'``) and :class:`LocalizerError` when
    the factory rejects the keyword arguments (the message names them and the localizer): a signature that
    does not take them, or any non-placebench exception the factory raises (``ValueError``,
    ``SystemExit``...), kept as ``__cause__``; a :class:`PlacebenchError` of the factory passes unchanged.
    """

    factory = localizer_factory(name)
    check_arguments(name, factory, kwargs)
    try:
        return factory(**kwargs)
    except PlacebenchError:
        raise
    except ModuleNotFoundError as exc:  # a lazy import of a package not installed here (torch in __init__)
        ep = _entry_points()[name]
        if not is_missing_dependency(ep, exc):
            raise LocalizerError(f"localizer {name!r} failed to import a module: {exc}") from exc
        raise missing_module_error(f"localizer {name!r}", ep, exc) from exc
    except (Exception, SystemExit) as exc:  # a plugin's own error: one line naming it and its arguments
        detail = f"sys.exit({exc.code!r})" if isinstance(exc, SystemExit) else str(exc) or "(no message)"
        raise LocalizerError(f"localizer {name!r} rejected its arguments {kwargs}: "
                             f"{type(exc).__name__}: {detail}") from exc
