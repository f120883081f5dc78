"""The placebench pytest plugin: fixtures for localizer authors' test suites (see ``docs/authors.md``).

Installing placebench registers this module under pytest's ``pytest11`` entry point, so the fixtures are
there in every test suite without a ``conftest.py`` line:

- ``placebench_route`` (session scope): a factory ``placebench_route(preset="easy", num_frames=40,
  image_size=(32, 32), seed=0, **overrides) -> EpisodeData`` (:func:`placebench.route_cache.cached_route`);
  each distinct set of arguments is built once per session and shared.
- ``placebench_env``: a fresh :class:`~placebench.env.core.PlaceRecognitionEnv` (a Gymnasium env) on the
  default route, closed after the test. Parametrize it indirectly for another route or environment
  options: ``@pytest.mark.parametrize("placebench_env", [{"preset": "hard", "ranking_k": 5}],
  indirect=True)`` (environment keywords go to the env, the rest to the route).

Loading the plugin costs what ``import placebench`` costs (gymnasium's registry, numpy); pandas, the
renderer and the environment are imported only when a fixture is used, and torch never.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Mapping
from typing import TYPE_CHECKING

import pytest

if TYPE_CHECKING:
    from placebench.env.core import PlaceRecognitionEnv
    from placebench.episode_data import EpisodeData


@pytest.fixture(scope="session")
def placebench_route() -> Callable[..., EpisodeData]:
    """Factory of small synthetic routes, cached for the session: ``placebench_route(preset="easy",
    num_frames=40, image_size=(32, 32), seed=0, **overrides)``. Pin ``placebench.testing.route_fingerprint``
    of the route your thresholds were chosen on."""
    from placebench.route_cache import cached_route

    return cached_route


@pytest.fixture
def placebench_env(request: pytest.FixtureRequest,
                   placebench_route: Callable[..., EpisodeData]) -> Iterator[PlaceRecognitionEnv]:
    """A fresh placebench Gymnasium environment on ``placebench_route()`` (or on the route and environment
    options of an indirect parametrization), closed after the test."""
    from placebench.env.core import make_env
    from placebench.env.registration import ENV_KWARGS
    from placebench.errors import EnvConfigError

    options = getattr(request, "param", None) or {}
    if not isinstance(options, Mapping):
        raise EnvConfigError(f"placebench_env: an indirect parameter must be a dict of route and environment "
                             f"options, got {options!r}")
    env_options = {k: v for k, v in options.items() if k in ENV_KWARGS and k != "image_size"}
    route_options = {k: v for k, v in options.items() if k not in env_options}
    env = make_env(placebench_route(**route_options), **env_options)
    try:
        yield env
    finally:
        env.close()

