"""``placebench new-localizer NAME [--dir DIR]``: write a ready package for a new localizer (see
:mod:`placebench.scaffold`)."""

from __future__ import annotations

import argparse


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "new-localizer", help="write a ready package for a new localizer, tests included",
        description="Write DIR/NAME: a package with a working minimal localizer (src/<package>/__init__.py, "
                    "docstrings saying what to fill in), its placebench.localizers entry point (pyproject.toml), "
                    "tests using the placebench pytest plugin (tests/test_<package>.py) and a README with the "
                    "commands. Nothing is ever overwritten (docs/authors.md).")
    p.add_argument("name", metavar="NAME",
                   help="the localizer's name: letters and digits, words joined by '-' or '_' (e.g. my-method)")
    p.add_argument("--dir", default=".", metavar="DIR", help="folder to create the package in (default: here)")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from placebench.scaffold import new_localizer

    target = new_localizer(args.name, args.dir)
    print(f"wrote {target}/")
    for path in sorted(p for p in target.rglob("*") if p.is_file()):
        print(f"  {path.relative_to(target)}")
    print(f"next:\n  cd {target}\n  pip install -e '.[test]'\n  pytest\n  placebench localizers list")
    return 0
