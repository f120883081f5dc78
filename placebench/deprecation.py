"""Old import paths that keep working after a rename, each with a :class:`DeprecationWarning`.

Two kinds of alias, both pointing at the one real module (nothing is copied, so ``old.X is new.X``):

* :func:`alias_module` is the whole body of a file left at the old path (``placebench/threads.py``): it warns
  once, when the old name is imported, and puts the new module in its place in :data:`sys.modules`, so
  ``import placebench.threads`` gives :mod:`placebench.thread_pools` itself (monkeypatching either name
  patches both).
* :class:`FunctionWithModuleAttributes` is the function ``placebench.leaderboard`` itself (calling it calls
  :func:`placebench.leaderboard_table.leaderboard`), which also answers the old module's attributes with a
  warning: code that reached the module through the package attribute (``placebench.leaderboard.build_table``,
  ``from placebench import leaderboard as LB; LB.load_runs``) keeps working.
* :func:`lazy_alias` makes a module object for an old path that must not exist as a file because the
  package attribute of that name is something else: ``placebench.leaderboard`` is the function, so the old
  module of that name (now :mod:`placebench.leaderboard_table`) is registered in :data:`sys.modules` only,
  and warns when one of its attributes is read (``from placebench.leaderboard import build_table``).

:data:`MOVED` lists every alias (old name -> new name); ``tests/test_deprecation.py`` checks each one and
that no code in the repository imports an old name.
"""

from __future__ import annotations

import functools
import importlib
import sys
import types
import warnings
from collections.abc import Callable
from typing import Any

__all__ = ["MOVED", "FunctionWithModuleAttributes", "alias_module", "lazy_alias"]

#: deprecated module path -> the module that now holds its contents (issue 23's renames)
MOVED: dict[str, str] = {
    "placebench.threads": "placebench.thread_pools",
    "placebench.env.render": "placebench.env.answer_view",
    "placebench.arguments": "placebench.checks",
    "placebench.sweep.extraction": "placebench.sharded_extraction",
    "placebench.leaderboard": "placebench.leaderboard_table",
    "baselines.training.netvlad": "baselines.training.description_branch",
}


def _forward(old: str, new: str, name: str, stacklevel: int) -> Any:
    """Attribute ``name`` of module ``new``, read for the deprecated name ``old`` (warning only if it exists)."""
    if name.startswith("__") and name.endswith("__"):
        raise AttributeError(name)  # the import machinery's and pickle's own probes warn nothing
    try:
        value = getattr(importlib.import_module(new), name)
    except AttributeError:  # nothing to warn about (tools such as pickle probe modules for names)
        raise AttributeError(f"module {old!r} has no attribute {name!r}") from None
    warnings.warn(_message(old, new), DeprecationWarning, stacklevel=stacklevel + 1)
    return value


def _message(old: str, new: str) -> str:
    return f"{old} is deprecated: it was renamed {new}; import {new} instead (the old name will be removed)"


def alias_module(old: str, new: str) -> types.ModuleType:
    """Warn that ``old`` is deprecated and make ``sys.modules[old]`` the module ``new``; returns it.

    Call it as the body of the module at the old path, with ``__name__``: the import system then hands the
    new module to whoever imported the old name (it reads :data:`sys.modules` back after running the file).
    """
    warnings.warn(_message(old, new), DeprecationWarning, stacklevel=3)
    module = importlib.import_module(new)
    sys.modules[old] = module
    return module


def lazy_alias(old: str, new: str) -> types.ModuleType:
    """A module named ``old`` whose every attribute is read from module ``new`` (imported on first use),
    warning with :class:`DeprecationWarning` each time one is found; register it in :data:`sys.modules` yourself."""
    alias = types.ModuleType(old, f"Deprecated alias of :mod:`{new}`: {_message(old, new)}.")

    def __getattr__(name: str) -> Any:
        return _forward(old, new, name, stacklevel=2)

    def __dir__() -> list[str]:
        return dir(importlib.import_module(new))

    alias.__getattr__ = __getattr__  # type: ignore[method-assign]  # PEP 562: read from the module's dict
    alias.__dir__ = __dir__  # type: ignore[method-assign]
    return alias


class FunctionWithModuleAttributes:
    """``function`` (calls, ``__doc__``, ``__name__``, :func:`inspect.signature` are its own) whose other
    attributes are those of module ``new``, read with a :class:`DeprecationWarning` naming ``old``: the name
    ``old`` used to be that module as well as the function."""

    def __init__(self, function: Callable[..., Any], *, old: str, new: str) -> None:
        functools.update_wrapper(self, function)
        self.__module__ = old.rpartition(".")[0]  # it is the package attribute ``old`` (pickled as such)
        self._old, self._new = old, new

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self.__wrapped__(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:  # only for names the function itself lacks
        if name.startswith("_"):
            raise AttributeError(name)
        return _forward(self._old, self._new, name, stacklevel=2)

    def __repr__(self) -> str:
        return f"<function {self.__wrapped__.__module__}.{self.__wrapped__.__qualname__}>"

    def __reduce__(self) -> str:
        return self._old.rpartition(".")[2]  # pickled by reference, as the package attribute it is
