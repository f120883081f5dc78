"""One canonical spelling of a scene class name, used wherever names are read, stored or compared.

Scene classes arrive spelled in several ways: Places365's ``categories_places365.txt`` writes ``/a/airfield``
and ``/b/bus_station/indoor`` (a one-letter alphabetical bucket before the name), label files write
``airfield`` or ``lake/natural``, a hand-made list may write ``Bus Station/Indoor``. Comparing such spellings
as strings silently scores a correct guess as wrong (a checkpoint trained on ``/a/airfield`` never "hits" a
West Lake label ``airfield``). Every component that reads class names (the dataset loaders, the traverse
metadata, the environment's vocabulary, the training data, the checkpoints and the localizers) passes them
through :func:`canonical_scene_name`, so two spellings of one class are one string everywhere.

The canonical form of a name:

1. surrounding white space removed;
2. a leading Places365 bucket ``/x/`` (one character between two slashes) removed, and any other leading
   ``/``: ``/a/airfield`` -> ``airfield``, ``/b/bakery/shop`` -> ``bakery/shop``;
3. lower case;
4. within each ``/``-separated part, runs of spaces and underscores become one ``_`` and the part is
   stripped: ``Bus Station / Indoor`` -> ``bus_station/indoor``.

A name that is empty, has an empty part (``lake//natural``) or ends in a class index (``/a/airfield 0``, a
whole ``categories_places365.txt`` line rather than a name) raises :class:`SceneNameError`.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from functools import lru_cache

from placebench.errors import MetadataError

__all__ = ["SceneNameError", "canonical_scene_name", "canonical_scene_names"]

_BUCKET = re.compile(r"^/[^/]/")
_SEPARATORS = re.compile(r"[\s_]+")
_TRAILING_INDEX = re.compile(r"\s\d+$")


class SceneNameError(MetadataError):
    """A scene class name cannot be canonicalised (empty, an empty part, a trailing class index) or two names
    of one vocabulary are spellings of the same class."""


def canonical_scene_name(name: str) -> str:
    """The canonical spelling of a scene class name (see the module docstring for the rules).

    Idempotent: ``canonical_scene_name(canonical_scene_name(x)) == canonical_scene_name(x)``.
    """
    if not isinstance(name, str):
        raise SceneNameError(f"a scene class name must be a string, got {type(name).__name__} {name!r}")
    return _canonical(name)


@lru_cache(maxsize=4096)  # every label of every image passes through here; vocabularies are small
def _canonical(name: str) -> str:
    text = name.strip()
    if _TRAILING_INDEX.search(text):
        raise SceneNameError(f"scene class name {name!r} ends in a number: a categories_places365.txt line "
                             "('/a/airfield 0') holds a name and a class index; pass the name only")
    text = _BUCKET.sub("", text).lstrip("/")
    parts = [_SEPARATORS.sub("_", p.strip().lower()).strip("_") for p in text.split("/")]
    if not text or any(not p for p in parts):
        raise SceneNameError(f"scene class name {name!r} is empty or has an empty part between slashes; "
                             "expected e.g. 'airfield' or 'lake/natural'")
    return "/".join(parts)


def canonical_scene_names(names: Iterable[str], *, where: str = "scene vocabulary") -> tuple[str, ...]:
    """A vocabulary in canonical spelling, order kept; :class:`SceneNameError` (naming ``where``) when two of
    its names are spellings of one class (their class indices would be ambiguous)."""
    out: list[str] = []
    seen: dict[str, str] = {}
    for raw in names:
        name = canonical_scene_name(raw)
        if name in seen:
            raise SceneNameError(f"{where}: {raw!r} and {seen[name]!r} are the same class {name!r}; a vocabulary "
                                 "lists each class once")
        seen[name] = raw
        out.append(name)
    return tuple(out)
