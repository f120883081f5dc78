"""Reading the text files of a dataset (label CSVs, class lists, image lists) as UTF-8, with typed errors.

A file that is not valid UTF-8 (a label file saved as Latin-1 or UTF-16, a binary file under a text name)
becomes a :class:`~placebench.errors.MetadataError` naming the file and the first bad byte, instead of a
bare ``UnicodeDecodeError`` that takes ``placebench data verify`` down.
"""

from __future__ import annotations

import os
from pathlib import Path

from placebench.errors import DatasetNotFoundError, MetadataError


def read_utf8(path: str | os.PathLike[str], *, what: str = "text file", bom: bool = False) -> str:
    """The text of ``path`` decoded as UTF-8 (``bom=True``: a leading byte-order mark is dropped)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError as exc:
        raise DatasetNotFoundError(f"{what} {str(p)!r} does not exist") from exc
    except OSError as exc:
        raise MetadataError(f"{what} {str(p)!r} cannot be read: {exc}") from exc
    try:
        return data.decode("utf-8-sig" if bom else "utf-8")
    except UnicodeDecodeError as exc:
        line = data[:exc.start].count(b"\n") + 1
        raise MetadataError(f"{p!s}:{line}: {what} is not UTF-8 (byte {data[exc.start]:#04x} at offset "
                            f"{exc.start}); save it as UTF-8") from None
