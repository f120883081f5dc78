"""Random JSON for the hypothesis searches over files users hand in (manifests, reports, sweep state): a value
strategy, every path into a document, and a copy of a document with the value at one path replaced."""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

from hypothesis import strategies as st

Path = tuple[Any, ...]


def json_values(*, text_size: int, max_leaves: int, extra: tuple[st.SearchStrategy, ...] = ()) -> st.SearchStrategy:
    """Any JSON value: null, booleans, integers, finite floats, short strings (and the ``extra`` atoms), nested
    in lists and objects of at most 3 items."""
    atoms = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(allow_nan=False),
                      st.text(max_size=text_size), *extra)
    return st.recursive(atoms, lambda inner: st.one_of(st.lists(inner, max_size=3),
                                                       st.dictionaries(st.text(max_size=text_size), inner,
                                                                       max_size=3)),
                        max_leaves=max_leaves)


def paths(obj: Any, prefix: Path = ()) -> Iterator[Path]:
    """Every path into ``obj`` (keys and list indices), the empty path (the whole document) first."""
    yield prefix
    if isinstance(obj, dict):
        for k, v in obj.items():
            yield from paths(v, (*prefix, k))
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            yield from paths(v, (*prefix, i))


def replaced(obj: Any, path: Path, value: Any) -> Any:
    """A copy of the JSON document ``obj`` with ``value`` at ``path`` (the empty path: ``value`` itself)."""
    if not path:
        return value
    doc = json.loads(json.dumps(obj))
    cur = doc
    for key in path[:-1]:
        cur = cur[key]
    cur[path[-1]] = value
    return doc
