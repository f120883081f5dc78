"""``placebench data verify NAME --root DIR``: check a local copy against its manifest.

Exit status 0 only when the copy is usable (every expected file present and decodable, no extra file in a
folder that belongs to the dataset, counts as the manifest says); otherwise a table of the problems
(kind, part, path, detail) and exit status 1.
"""

from __future__ import annotations

import argparse

from placebench.cli.data import MAX_ROWS_PER_KIND, format_table
from placebench.datasets.layout import PROBLEM_KINDS


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser("verify", help="check a local copy of a dataset",
                              description="Check a local copy: counts, missing, extra and undecodable files. "
                                          "Exit 0 only when the copy is usable.")
    p.add_argument("name", help="dataset name (see `placebench data list`)")
    p.add_argument("--root", required=True, help="folder of the local copy")
    p.add_argument("--part", default=None,
                   help="check only one traverse / split / route (e.g. day_left, test, red)")
    p.add_argument("--no-decode", action="store_true", help="skip decoding the images (existence checks only)")
    p.add_argument("--all", action="store_true", help=f"print every problem, not the first {MAX_ROWS_PER_KIND} "
                                                     f"of each kind")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from placebench.datasets.layout import verify

    report = verify(args.name, args.root, part=args.part, decode=not args.no_decode)
    counts = [[part, str(found), str(expected)] for part, (found, expected) in report.counts.items()]
    if counts:
        print(format_table(["part", "found", "expected"], counts))
        print()
    if report.notes:
        shown = report.notes if args.all else report.notes[:MAX_ROWS_PER_KIND]
        rows = [[n.kind, n.path, n.detail] for n in shown]
        if len(shown) < len(report.notes):
            rows.append(["", f"... and {len(report.notes) - len(shown)} more", "(use --all)"])
        print("notes (these do not make the copy unusable):")
        print(format_table(["note", "path", "detail"], rows))
        print()
    if report.ok:
        print(f"{report.dataset}: the copy at {report.root} is usable")
        return 0
    rows = []
    by_kind = report.by_kind()
    for kind in sorted(by_kind, key=lambda k: PROBLEM_KINDS.index(k) if k in PROBLEM_KINDS else len(PROBLEM_KINDS)):
        problems = by_kind[kind]
        shown = problems if args.all else problems[:MAX_ROWS_PER_KIND]
        rows += [[p.kind, p.part, p.path, p.detail] for p in shown]
        if len(shown) < len(problems):
            rows.append([kind, "", f"... and {len(problems) - len(shown)} more", "(use --all)"])
    print(format_table(["problem", "part", "path", "detail"], rows))
    summary = ", ".join(f"{len(v)} {k}" for k, v in by_kind.items())
    print(f"\n{report.dataset}: the copy at {report.root} is NOT usable ({summary})")
    return 1
