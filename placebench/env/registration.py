"""The registered environment ids: one list of ``gymnasium.register`` calls (:data:`ENVIRONMENTS`).

``import placebench`` registers them, so ``gymnasium.make("placebench/Synthetic-v0")`` works after it
(``gymnasium.make("placebench:placebench/Synthetic-v0")`` works even without the import: Gymnasium imports
the module named before the colon).

Every id accepts the :class:`~placebench.env.core.PlaceRecognitionEnv` keywords (``image_size``,
``ranking_k``, ``false_positive_penalty``, ``protocol``, ``episode_length``, ``render_mode``); every other
keyword goes to the dataset: ``placebench.datasets.synthetic(...)`` for the synthetic route (``preset``,
``seed``, ``num_frames``, ...), ``placebench.datasets.load(name, root=..., ...)`` for a named dataset
(``traverses``, ``route``, ``split``, ``tolerance``... as its manifest allows), and
``placebench.datasets.from_vprbench(root, ...)`` for a VPR-Bench folder.

``sealed=True`` (``placebench/Synthetic-v0`` only; ``placebench run --sealed``) draws the route seed from
OS entropy for leaderboard runs: see :func:`synthetic_env`.
"""

from __future__ import annotations

import os
import secrets
from typing import TYPE_CHECKING, Any

import gymnasium
import numpy as np

from placebench.errors import EnvConfigError

if TYPE_CHECKING:
    from placebench.env.core import PlaceRecognitionEnv

#: The keyword arguments that configure the environment itself (the rest configure the dataset): the
#: keyword-only parameters of ``PlaceRecognitionEnv.__init__`` (a test keeps the two in step). Spelled out
#: so that registering the ids on ``import placebench`` imports neither pandas nor the environment.
ENV_KWARGS: frozenset[str] = frozenset(
    {"image_size", "ranking_k", "false_positive_penalty", "protocol", "episode_length", "render_mode"})

#: The default environment id.
DEFAULT_ENV_ID = "placebench/Synthetic-v0"


def _split(kwargs: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    env = {k: v for k, v in kwargs.items() if k in ENV_KWARGS}
    data = {k: v for k, v in kwargs.items() if k not in ENV_KWARGS}
    return env, data


#: bits of OS entropy in a sealed route seed (fits an int64, far beyond trying every seed)
SEALED_SEED_BITS = 63


def _sealed(value: Any) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise EnvConfigError(f"sealed must be true or false, got {type(value).__name__} {value!r}")
    return bool(value)


def synthetic_env(*, sealed: bool = False, **kwargs: Any) -> PlaceRecognitionEnv:
    """``placebench/Synthetic-v0``: the built-in synthetic route (no download, deterministic per ``seed``).

    ``image_size`` is handed to the generator too, so frames are rendered at that size, not resized.

    ``sealed=True`` (leaderboard runs, ``placebench run --sealed``): the route seed is drawn from OS entropy
    (:data:`SEALED_SEED_BITS` bits from :mod:`secrets`), so no localizer can find it by trying seeds, and the
    route is generated sealed (``synthetic(seed, sealed=True)``: world, database and query from separate
    SHA-256 keys of the seed, so the database leads to nothing of the query). The seed is known only to the
    episode data, which the runner reads for the report after the run (``metadata["dataset"]["info"]["seed"]``,
    with ``"sealed": true``; ``synthetic(seed, sealed=True)`` regenerates the route). A ``seed`` cannot be
    given with it.
    """
    from placebench.datasets import synthetic
    from placebench.env.core import PlaceRecognitionEnv, parse_image_size

    env_kwargs, data_kwargs = _split(kwargs)
    if env_kwargs.get("image_size") is not None:
        data_kwargs["image_size"] = parse_image_size(env_kwargs["image_size"])
    if _sealed(sealed):
        if "seed" in data_kwargs:
            raise EnvConfigError("sealed=True draws the route seed from OS entropy; do not pass seed= with it")
        data_kwargs["seed"] = secrets.randbits(SEALED_SEED_BITS)
    return PlaceRecognitionEnv(synthetic(sealed=bool(sealed), **data_kwargs), **env_kwargs)


def _refuse_sealed(sealed: Any, what: str) -> None:
    if _sealed(sealed):
        raise EnvConfigError(f"sealed=True applies to generated routes (placebench/Synthetic-v0): the queries of "
                             f"{what} are files a localizer can read")


def dataset_env(*, dataset: str, root: str | os.PathLike[str] | None = None, sealed: bool = False,
                **kwargs: Any) -> PlaceRecognitionEnv:
    """A named dataset (``placebench.datasets.load(dataset, root=root, **options)``) as an environment."""
    from placebench.datasets import load
    from placebench.env.core import PlaceRecognitionEnv

    _refuse_sealed(sealed, f"dataset {dataset!r}")
    env_kwargs, options = _split(kwargs)
    return PlaceRecognitionEnv(load(dataset, root=root, **options), **env_kwargs)


def vprbench_env(*, root: str | os.PathLike[str], sealed: bool = False, **kwargs: Any) -> PlaceRecognitionEnv:
    """A VPR-Bench / VPR_Tutorial dataset folder (``placebench.datasets.from_vprbench(root, **options)``)."""
    from placebench.datasets import from_vprbench
    from placebench.env.core import PlaceRecognitionEnv

    _refuse_sealed(sealed, "a VPR-Bench folder")
    env_kwargs, options = _split(kwargs)
    return PlaceRecognitionEnv(from_vprbench(root, **options), **env_kwargs)


_HERE = "placebench.env.registration"

#: One entry per registered id: the keyword arguments of its ``gymnasium.register`` call.
ENVIRONMENTS: tuple[dict[str, Any], ...] = (
    {"id": "placebench/Synthetic-v0", "entry_point": f"{_HERE}:synthetic_env"},
    {"id": "placebench/GardensPoint-v0", "entry_point": f"{_HERE}:dataset_env",
     "kwargs": {"dataset": "gardens_point"}},
    {"id": "placebench/Pittsburgh30k-v0", "entry_point": f"{_HERE}:dataset_env",
     "kwargs": {"dataset": "pittsburgh30k"}},
    {"id": "placebench/Pittsburgh250k-v0", "entry_point": f"{_HERE}:dataset_env",
     "kwargs": {"dataset": "pittsburgh250k"}},
    {"id": "placebench/WestLake-v0", "entry_point": f"{_HERE}:dataset_env",
     "kwargs": {"dataset": "west_lake"}},
    {"id": "placebench/VPRBench-v0", "entry_point": f"{_HERE}:vprbench_env"},
)


def register_envs() -> None:
    """Register every id of :data:`ENVIRONMENTS` with Gymnasium (ids already registered are kept)."""
    for spec in ENVIRONMENTS:
        if spec["id"] not in gymnasium.registry:
            gymnasium.register(**spec, disable_env_checker=True)


def env_ids() -> list[str]:
    """The registered placebench environment ids."""
    return [spec["id"] for spec in ENVIRONMENTS]


register_envs()
