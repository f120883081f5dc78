"""Whether to show a tqdm progress bar: the caller's ``progress`` flag, overridden by ``TQDM_DISABLE``.

tqdm reads ``TQDM_DISABLE`` itself only from version 4.66 on (placebench accepts 4.65), only once, when
tqdm is first imported, and only as a default that an explicit ``tqdm(disable=...)`` overrides; so a bar
created with ``disable=not progress`` would ignore it. :func:`show_progress` reads it at every call.
"""

from __future__ import annotations

import os

__all__ = ["show_progress"]

#: values of ``TQDM_DISABLE`` that do *not* disable the bars (anything else does, as in tqdm: ``1``, ``true``)
_FALSE_WORDS = frozenset({"", "0", "false", "no", "off"})


def show_progress(progress: bool = True) -> bool:
    """``progress``, unless the environment variable ``TQDM_DISABLE`` is set to a true value."""
    return bool(progress) and os.environ.get("TQDM_DISABLE", "").strip().lower() in _FALSE_WORDS
