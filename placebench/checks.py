"""Checks of a localizer's (or matcher's) constructor arguments: the value asked for, or a clear error.

A constructor that does ``int(window)`` silently turns ``2.5`` into 2, ``True`` into 1 and accepts ``"3"``
nowhere near where it was given; one that does ``if window < 1`` raises a bare ``TypeError`` for a string.
These helpers refuse every value that is not exactly what is expected and name the argument, the value
(with its type) and what was expected, in the error class the caller chooses (default
:class:`~placebench.errors.LocalizerArgumentError`, so ``placebench run`` reports it in one line with exit
status 2). Plugins may use them too::

    from placebench.checks import check_int, check_number

    self.window = check_int(window, "window", minimum=1, who="my-localizer")

- integers: Python ``int`` or numpy integer, never ``bool`` (``True`` is not 1 here), never a float, even
  ``2.0`` (a JSON ``2.0`` on the command line is a float: an integer argument is written ``2``);
- numbers: ``int``, ``float`` or a numpy number, never ``bool`` nor a string, finite (no NaN or inf);
- sequences: a list, tuple or 1-D numpy array (never a string) of such items.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Collection
from typing import Any

import numpy as np

from placebench.errors import LocalizerArgumentError

__all__ = ["check_choice", "check_int", "check_ints", "check_number", "check_numbers"]


def _got(value: Any) -> str:
    text = repr(value)
    if len(text) > 60:
        text = text[:57] + "..."
    return f"{type(value).__name__} {text}"


def _range(minimum: float | None, maximum: float | None, above: float | None) -> str:
    parts = []
    if above is not None:
        parts.append(f"> {above:g}")
    if minimum is not None:
        parts.append(f">= {minimum:g}")
    if maximum is not None:
        parts.append(f"<= {maximum:g}")
    return " and ".join(parts)


def _prefix(who: str) -> str:
    return f"{who}: " if who else ""


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _is_number(value: Any) -> bool:
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def check_int(value: Any, name: str, *, minimum: int | None = None, maximum: int | None = None, who: str = "",
              error: type[Exception] = LocalizerArgumentError) -> int:
    """``value`` as an ``int`` when it is an integer (not a bool, not a float) in ``[minimum, maximum]``;
    else ``error("WHO: NAME must be an integer >= MINIMUM, got TYPE VALUE")``."""
    bounds = _range(minimum, maximum, None)
    if not _is_int(value) or (minimum is not None and value < minimum) or (maximum is not None and value > maximum):
        raise error(f"{_prefix(who)}{name} must be an integer{' ' + bounds if bounds else ''}, got {_got(value)}")
    return int(value)


def check_number(value: Any, name: str, *, minimum: float | None = None, maximum: float | None = None,
                 above: float | None = None, who: str = "", error: type[Exception] = LocalizerArgumentError) -> float:
    """``value`` as a ``float`` when it is a finite real number (not a bool, not a string) with
    ``value >= minimum``, ``value <= maximum`` and ``value > above`` (each bound when given); else ``error``
    naming ``name``, the value and the range."""
    bounds = _range(minimum, maximum, above)
    ok = _is_number(value) and math.isfinite(float(value))
    if ok:
        v = float(value)
        ok = ((minimum is None or v >= minimum) and (maximum is None or v <= maximum)
              and (above is None or v > above))
    if not ok:
        raise error(f"{_prefix(who)}{name} must be a finite number{' ' + bounds if bounds else ''}, "
                    f"got {_got(value)}")
    return float(value)


def _items(value: Any, name: str, what: str, who: str, error: type[Exception]) -> list[Any]:
    if isinstance(value, np.ndarray) and value.ndim == 1:
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return list(value)
    raise error(f"{_prefix(who)}{name} must be {what}, got {_got(value)}")


def check_ints(value: Any, name: str, *, count: int | None = None, minimum: int | None = None, who: str = "",
               error: type[Exception] = LocalizerArgumentError) -> tuple[int, ...]:
    """``value`` as a tuple of integers (each as :func:`check_int`), exactly ``count`` of them when given,
    at least one otherwise."""
    bounds = _range(minimum, None, None)
    many = f"{count} integers" if count is not None else "a non-empty list of integers"
    what = f"{many}{' ' + bounds if bounds else ''}" if count != 1 else f"an integer{' ' + bounds if bounds else ''}"
    items = _items(value, name, what, who, error)
    if (len(items) != count if count is not None else not items) or not all(
            _is_int(v) and (minimum is None or v >= minimum) for v in items):
        raise error(f"{_prefix(who)}{name} must be {what}, got {_got(value)}")
    return tuple(int(v) for v in items)


def check_numbers(value: Any, name: str, *, minimum: float | None = None, above: float | None = None,
                  who: str = "", error: type[Exception] = LocalizerArgumentError) -> tuple[float, ...]:
    """``value`` as a non-empty tuple of finite numbers (each as :func:`check_number`)."""
    bounds = _range(minimum, None, above)
    what = f"a non-empty list of finite numbers{' ' + bounds if bounds else ''}"
    items = _items(value, name, what, who, error)
    if not items:
        raise error(f"{_prefix(who)}{name} must be {what}, got {_got(value)}")
    for i, v in enumerate(items):
        check_number(v, f"{name}[{i}]", minimum=minimum, above=above, who=who, error=error)
    return tuple(float(v) for v in items)


def check_choice(value: Any, name: str, choices: Collection[str], *, who: str = "",
                 error: type[Exception] = LocalizerArgumentError) -> str:
    """``value`` when it is one of the strings ``choices``; else ``error`` listing them."""
    if not isinstance(value, str) or value not in choices:
        raise error(f"{_prefix(who)}{name} must be one of {', '.join(map(repr, sorted(choices)))}, "
                    f"got {_got(value)}")
    return value
