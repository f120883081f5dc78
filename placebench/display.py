"""Text from files and plugins, made safe to show: on a terminal, in a CSV cell, in a plot label.

Names come from other people: a dataset's folder, a localizer's ``name``, a file name in a downloaded copy.
A terminal escape (``ESC [ 2 J``), a carriage return or a newline in one rewrites or forges what the terminal
shows; a ``$...$`` in a plot label is parsed by matplotlib as mathtext (a malformed one crashes the plot).
:func:`printable` escapes every non-printable character the way Python's ``repr`` does (``\\x1b``, ``\\r``,
``\\n``, ``\\u202e``), so what is shown is exactly what is there; :data:`PLAIN_TEXT` makes matplotlib draw
every label as plain text.
"""

from __future__ import annotations

__all__ = ["PLAIN_TEXT", "printable"]

#: matplotlib settings under which every label is drawn as the literal text (no mathtext, no LaTeX)
PLAIN_TEXT = {"text.parse_math": False, "text.usetex": False}


def _escape(ch: str) -> str:
    code = ord(ch)
    if ch in "\n\r\t":
        return {"\n": "\\n", "\r": "\\r", "\t": "\\t"}[ch]
    return f"\\x{code:02x}" if code < 0x100 else f"\\u{code:04x}" if code < 0x10000 else f"\\U{code:08x}"


def printable(text: object) -> str:
    """``str(text)`` with every character that is not printable (control and format characters, line and
    paragraph separators: what ``str.isprintable`` rejects, the space excepted) written as its escape."""
    s = str(text)
    if s.isprintable():
        return s
    return "".join(ch if ch.isprintable() or ch == " " else _escape(ch) for ch in s)
