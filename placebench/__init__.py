"""placebench: a Gymnasium benchmark for visual localization and scene recognition in assistive navigation.

The public API is imported lazily, so ``import placebench`` stays cheap (and never imports torch).
"""

from __future__ import annotations

import importlib
import sys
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
    "leaderboard": "placebench.leaderboard_table",
    "paired_comparison": "placebench.compare",
    "check_localizer": "placebench.testing",
    "create_localizer": "placebench.registry",
}

#: exports whose name was also a module until issue 23: the function answers that module's attributes, with a
#: DeprecationWarning (placebench.deprecation.FunctionWithModuleAttributes)
_FORMER_MODULES: dict[str, str] = {"leaderboard": "placebench.leaderboard"}

__all__ = ["__version__", *sorted(_EXPORTS)]


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        if name in _FORMER_MODULES:
            from placebench.deprecation import FunctionWithModuleAttributes

            value = FunctionWithModuleAttributes(value, old=_FORMER_MODULES[name], new=_EXPORTS[name])
            globals()[name] = value  # one object: identity and pickling by reference hold
        return value
    raise AttributeError(f"module 'placebench' has no attribute {name!r}")


def __dir__() -> list[str]:
    return __all__


# ``placebench.leaderboard`` is the function; the module of that name was renamed ``leaderboard_table``. Its old
# path stays importable as a warning alias that exists only in sys.modules (a file of that name would rebind
# the package attribute to itself when imported): ``from placebench.leaderboard import build_table`` warns, as
# ``placebench.leaderboard.build_table`` does (see _FORMER_MODULES).
sys.modules.setdefault("placebench.leaderboard", importlib.import_module("placebench.deprecation").lazy_alias(
    "placebench.leaderboard", "placebench.leaderboard_table"))

# Register the placebench/... Gymnasium ids (imports gymnasium only, not the environment or pandas), so that
# ``gymnasium.make("placebench/Synthetic-v0")`` works after ``import placebench``.
importlib.import_module("placebench.env.registration")
