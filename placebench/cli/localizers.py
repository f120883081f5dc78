"""``placebench localizers list``: the localizers registered under the entry-point group ``placebench.localizers``."""

from __future__ import annotations

import argparse


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    parser = subparsers.add_parser("localizers", help="list the registered localizers",
                                   description="List the localizers registered under the entry-point group "
                                               "'placebench.localizers'.")
    sub = parser.add_subparsers(dest="localizers_command", metavar="SUBCOMMAND")
    sub.required = True
    lst = sub.add_parser("list", help="list the registered localizer names",
                         description="List the registered localizers: name, entry point, distribution and "
                                     "whether what it needs is installed (read from the extras its entry point "
                                     "declares, e.g. torch). Nothing is imported unless --describe is given.")
    lst.add_argument("--describe", action="store_true",
                     help="also import each localizer and print the first line of its docstring")
    lst.set_defaults(func=run_list)
    return parser


def run_list(args: argparse.Namespace) -> int:
    from placebench.registry import localizer_entries

    entries = localizer_entries()
    if not entries:
        print("no localizers are registered (group 'placebench.localizers')")
        return 0
    headers = ["name", "entry point", "distribution", "available"] + (["summary"] if args.describe else [])
    rows = []
    for e in entries:
        missing = e.missing()
        row = [e.name, e.target, e.distribution or "?",
               f"no: needs {', '.join(missing)} ({e.install_hint()})" if missing else "yes"]
        if args.describe and missing:
            row.append("-")  # not importable here: the 'available' column says what to install
        elif args.describe:
            try:
                row.append(e.summary())
            except Exception as exc:  # a broken plugin must not hide the others
                row.append(f"(cannot import: {type(exc).__name__}: {exc})")
        rows.append(row)
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(headers)]
    print("  ".join(h.ljust(w) for h, w in zip(headers, widths)).rstrip())
    print("  ".join("-" * w for w in widths))
    for r in rows:
        print("  ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip())
    return 0
