"""The localizer registry: localizers are found by name through the entry-point group ``placebench.localizers``.

A package registers a localizer by naming its class (or any factory returning a localizer) in its
``pyproject.toml``; the built-in baselines register exactly this way::

    [project.entry-points."placebench.localizers"]
    pixel-nn = "baselines.sanity:PixelNNLocalizer"

Nothing is imported until a localizer is asked for by name, so listing the names never loads torch.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points
from typing import Any

from placebench.errors import LocalizerError, PlacebenchError, UnknownNameError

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
        """Import and return the factory (usually the localizer class)."""
        return _entry_points()[self.name].load()

    def summary(self) -> str:
        """The first line of the factory's docstring (imports its module)."""
        doc = getattr(self.load(), "__doc__", None) or ""
        return doc.strip().splitlines()[0] if doc.strip() else ""


def _entry_points() -> dict[str, EntryPoint]:
    eps: dict[str, EntryPoint] = {}
    for ep in entry_points(group=GROUP):
        eps.setdefault(ep.name, ep)  # the first distribution to claim a name wins, consistently
    return eps


def localizer_entries() -> list[LocalizerEntry]:
    """Every registered localizer, sorted by name (nothing is imported)."""
    out = []
    for name, ep in sorted(_entry_points().items()):
        dist = getattr(getattr(ep, "dist", None), "name", None)
        out.append(LocalizerEntry(name=name, target=ep.value, distribution=dist))
    return out


def available_localizers() -> list[str]:
    """The registered localizer names, sorted."""
    return sorted(_entry_points())


def localizer_factory(name: str) -> Any:
    """The class or factory registered under ``name``; :class:`UnknownNameError` lists the known names."""
    eps = _entry_points()
    if name not in eps:
        raise UnknownNameError("localizer", name, sorted(eps))
    return eps[name].load()


def create_localizer(name: str, **kwargs: Any) -> Any:
    """A new localizer: ``localizer_factory(name)(**kwargs)``.

    Raises :class:`UnknownNameError` for an unregistered name and :class:`LocalizerError` when the
    factory rejects the keyword arguments (the message names them and the localizer): a signature that
    does not take them, or any non-placebench exception the factory raises (``ValueError``,
    ``SystemExit``...), kept as ``__cause__``; a :class:`PlacebenchError` of the factory passes unchanged.
    """
    import inspect

    factory = localizer_factory(name)
    try:
        signature = inspect.signature(factory)
    except (TypeError, ValueError):  # some builtins have no signature: let the call decide
        signature = None
    if signature is not None:
        try:
            signature.bind(**kwargs)
        except TypeError as exc:
            params = [p for p in signature.parameters if p not in ("self", "args", "kwargs")]
            raise LocalizerError(f"localizer {name!r} does not accept the arguments {sorted(kwargs)}: {exc}; "
                                 f"its parameters: {', '.join(params) or '(none)'}") from exc
    try:
        return factory(**kwargs)
    except PlacebenchError:
        raise
    except (Exception, SystemExit) as exc:  # a plugin's own error: one line naming it and its arguments
        detail = f"sys.exit({exc.code!r})" if isinstance(exc, SystemExit) else str(exc) or "(no message)"
        raise LocalizerError(f"localizer {name!r} rejected its arguments {kwargs}: "
                             f"{type(exc).__name__}: {detail}") from exc
