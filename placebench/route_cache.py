"""Synthetic routes for localizer authors' tests, built once per process, and the fingerprint to pin.

:func:`cached_route` is what the pytest plugin's ``placebench_route`` fixture hands out and what the assert
helpers of :mod:`placebench.testing` run on when no route is given: a small, fast
:func:`~placebench.synthetic.route.synthetic` route (by default the ``easy`` preset, 40 database frames of
32 x 32 pixels, seed 0), memoised by its arguments so that every test of a session shares one object.

:func:`route_fingerprint` is the fingerprint to pin in a test (``assert route_fingerprint(route) == "..."``):
the SHA-256 of the generator version, the seed and the resolved parameters
(:func:`~placebench.synthetic.route.recipe_fingerprint`). It is the same on every machine, and it changes
exactly when placebench would render a different route for the same arguments (a new generator version or
new preset defaults), which is when thresholds chosen on the old route need another look.
``EpisodeData.fingerprint()`` is not for pinning across machines: it also digests the frame positions,
which come out of trigonometry and may differ in the last bit between CPUs and numpy builds.
"""

from __future__ import annotations

import json
import threading
from typing import Any

from placebench.episode_data import EpisodeData
from placebench.errors import SyntheticConfigError

__all__ = ["DEFAULT_ROUTE", "cached_route", "clear_route_cache", "route_fingerprint"]

#: The arguments of the default test route (``placebench_route()`` with no arguments).
DEFAULT_ROUTE: dict[str, Any] = {"preset": "easy", "num_frames": 40, "image_size": (32, 32), "seed": 0}

_CACHE: dict[str, EpisodeData] = {}
_LOCK = threading.Lock()


def _key(arguments: dict[str, Any]) -> str:
    try:
        return json.dumps(arguments, sort_keys=True)
    except TypeError as exc:
        raise SyntheticConfigError(f"placebench_route: arguments must be plain values (numbers, strings, lists, "
                                   f"dicts), got {arguments!r}: {exc}") from None


def cached_route(preset: str = DEFAULT_ROUTE["preset"], num_frames: int = DEFAULT_ROUTE["num_frames"],
                 image_size: tuple[int, int] = DEFAULT_ROUTE["image_size"], seed: int = DEFAULT_ROUTE["seed"],
                 **overrides: Any) -> EpisodeData:
    """The synthetic route of these arguments, built on first use and shared afterwards.

    Arguments are those of :func:`placebench.synthetic.route.synthetic` (``overrides``: any route parameter,
    e.g. ``alias_prob=0.5`` or ``query__season="winter"``); bad ones raise its errors
    (:class:`~placebench.errors.SyntheticConfigError`, :class:`~placebench.errors.UnknownNameError`).
    Frames are rendered lazily and deterministically, so sharing the object is safe; treat it as read-only.
    """
    size = tuple(image_size) if isinstance(image_size, (list, tuple)) else image_size  # synthetic() judges it
    arguments = {"preset": preset, "num_frames": num_frames, "image_size": size, "seed": seed, **overrides}
    key = _key(arguments)
    with _LOCK:
        route = _CACHE.get(key)
        if route is None:
            from placebench.synthetic.route import synthetic

            route = synthetic(preset, seed=seed, num_frames=num_frames, image_size=size, **overrides)
            _CACHE[key] = route
    return route


def clear_route_cache() -> None:
    """Forget every cached route (the next :func:`cached_route` call builds afresh)."""
    with _LOCK:
        _CACHE.clear()


def route_fingerprint(route: EpisodeData) -> str:
    """The machine-independent fingerprint of a synthetic route: the one to pin in tests.

    Raises :class:`~placebench.errors.SyntheticConfigError` for episode data that is not a synthetic route
    (a dataset on disk is pinned by ``EpisodeData.fingerprint()`` and its files instead).
    """
    from placebench.synthetic.route import recipe_fingerprint

    info = getattr(route, "info", None)
    if not isinstance(route, EpisodeData) or not isinstance(info, dict) or not {"generator", "params", "seed"} <= set(
            info):
        raise SyntheticConfigError(f"route_fingerprint needs a synthetic route (placebench_route(...) or "
                                   f"placebench.datasets.synthetic(...)), got {route!r}")
    return recipe_fingerprint(info["params"], int(info["seed"]), sealed=bool(info.get("sealed", False)),
                              generator=str(info["generator"]))
