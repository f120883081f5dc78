"""placebench: a Gymnasium benchmark for visual localization and scene recognition in assistive navigation.

The public API is imported lazily, so ``import placebench`` stays cheap (and never imports torch).
"""

from __future__ import annotations

import importlib
from importlib.metadata import PackageNotFoundError, version
from typing import Any

try:
    __version__ = version("placebench")
except PackageNotFoundError:  # running from a source tree without installation
    __version__ = "0.0.0+unknown"

#: public name -> module that defines it
_EXPORTS: dict[str, str] = {
    "Traverse": "placebench.traverse",
    "GroundTruth": "placebench.ground_truth",
    "EpisodeData": "placebench.episode_data",
    "Answer": "placebench.localizer",
    "Localizer": "placebench.localizer",
    "RunEnvironment": "placebench.localizer",
    "PlacebenchError": "placebench.errors",
    "PlaceRecognitionEnv": "placebench.env.core",
    "make_env": "placebench.env.core",
    "evaluate": "placebench.evaluation",
    "Report": "placebench.report",
    "leaderboard": "placebench.leaderboard",
    "paired_comparison": "placebench.compare",
}

__all__ = ["__version__", *sorted(_EXPORTS)]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(_EXPORTS[name]), name)
    raise AttributeError(f"module 'placebench' has no attribute {name!r}")


def __dir__() -> list[str]:
    return __all__


# Register the placebench/... Gymnasium ids (imports gymnasium only, not the environment or pandas), so that
# ``gymnasium.make("placebench/Synthetic-v0")`` works after ``import placebench``.
importlib.import_module("placebench.env.registration")
