"""The runner owns the episode: while a localizer method runs, the run's environment refuses ``reset``/``step``.

A localizer that holds the environment it is evaluated on (a closure, an attribute) could call
``env.reset()`` or ``env.step()`` itself mid-episode; the runner's own next step would then score a frame the
localizer chose, and the report would hold duplicated or misaligned rows. :class:`EpisodeFence` makes every
layer of the run's environment (each wrapper down to the core, and each sub-environment of a synchronous
vector environment) refuse those calls for as long as a localizer method runs, with an
:class:`~placebench.errors.EnvStateError` that names the localizer and the method it was in. The refusal is
remembered (:attr:`EpisodeFence.violation`), so a localizer that catches the error still stops the run.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from placebench.errors import EnvStateError

__all__ = ["EpisodeFence"]

_METHODS = ("reset", "step")


def _layers(env: Any) -> Iterator[Any]:
    """``env``, the environments it wraps (``.env`` down to the core) and, for a synchronous vector
    environment, every layer of each sub-environment (``.envs``)."""
    seen: set[int] = set()
    stack = [env]
    while stack:
        layer = stack.pop()
        if layer is None or id(layer) in seen:
            continue
        seen.add(id(layer))
        yield layer
        stack.append(layer.__dict__.get("env"))
        stack.extend(layer.__dict__.get("envs", None) or ())


class EpisodeFence:
    """Blocks ``reset``/``step`` on every layer of ``env`` inside :meth:`guard` (see the module docstring)."""

    def __init__(self, env: Any, localizer: str) -> None:
        self.layers = [layer for layer in _layers(env) if hasattr(layer, "__dict__")]
        self.localizer = localizer
        #: the first refused call's message, kept after the guard ends (``None``: none was attempted)
        self.violation: str | None = None

    def _refuse(self, method: str, phase: str) -> Callable[..., Any]:
        def refused(*_args: Any, **_kwargs: Any) -> Any:
            message = (f"{self.localizer} called env.{method}() from inside its {phase}(): the runner owns the "
                       f"episode (it alone resets and steps the environment); a localizer answers the "
                       f"observation it is handed and must not drive the environment")
            if self.violation is None:
                self.violation = message
            raise EnvStateError(message)

        return refused

    @contextmanager
    def guard(self, phase: str) -> Iterator[None]:
        """While the block runs (a localizer's ``phase`` method), ``reset``/``step`` of the run's environment
        raise :class:`EnvStateError`; the instance attributes that do so are removed afterwards."""
        patched: list[tuple[Any, str, Any]] = []
        try:
            for layer in self.layers:
                for method in _METHODS:
                    patched.append((layer, method, layer.__dict__.get(method, _MISSING)))
                    layer.__dict__[method] = self._refuse(method, phase)
            yield
        finally:
            for layer, method, previous in reversed(patched):
                if previous is _MISSING:
                    layer.__dict__.pop(method, None)
                else:
                    layer.__dict__[method] = previous


_MISSING = object()
