"""``placebench data``: list, describe and verify datasets (and preview them, with the synthetic-route tools).

Subcommands are data: :data:`SUBCOMMANDS` lists the modules that define them, each with
``add_parser(subparsers)`` setting ``func``. This module defines ``list``, ``describe`` and ``verify``;
``preview`` comes from ``placebench.cli.data_preview`` and is skipped while that module does not exist.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from types import ModuleType

#: modules providing ``placebench data`` subcommands, in help order
SUBCOMMANDS: list[str] = [
    "placebench.cli.data_list",
    "placebench.cli.data_describe",
    "placebench.cli.data_verify",
    "placebench.cli.data_preview",
]

#: how many problems of one kind ``verify`` prints before summarising the rest
MAX_ROWS_PER_KIND = 20


def _subcommand_modules() -> list[ModuleType]:
    modules = []
    for name in SUBCOMMANDS:
        try:
            modules.append(importlib.import_module(name))
        except ModuleNotFoundError as exc:
            if exc.name != name:  # a missing dependency inside an existing module is a real error
                raise
    return modules


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = subparsers.add_parser("data", help="list, describe and verify datasets",
                                   description="List, describe and verify datasets.")
    sub = parser.add_subparsers(dest="data_command", metavar="SUBCOMMAND")
    sub.required = True
    for module in _subcommand_modules():
        module.add_parser(sub)
    return parser


# --- helpers used by the subcommand modules ---------------------------------------------------------
def format_table(headers: list[str], rows: list[list[str]]) -> str:
    """A plain-text table with left-aligned columns; every cell :func:`~placebench.display.printable` (a
    newline or a terminal escape in a file name is shown escaped, never sent to the terminal)."""
    from placebench.display import printable

    headers = [printable(h) for h in headers]
    rows = [[printable(c) for c in r] for r in rows]
    widths = [max(len(h), *(len(r[i]) for r in rows)) if rows else len(h) for i, h in enumerate(headers)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(headers, widths)).rstrip(),
             "  ".join("-" * w for w in widths)]
    lines += ["  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in rows]
    return "\n".join(lines)


def print_err(*args: object) -> None:
    print(*args, file=sys.stderr)
