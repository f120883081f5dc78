"""``placebench data list``: every known dataset with its traverses, counts and ground-truth rule."""

from __future__ import annotations

import argparse
import json

from placebench.cli.data import format_table


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser("list", help="list the known datasets",
                              description="List the known datasets (built-in manifests and $PLACEBENCH_MANIFESTS).")
    p.add_argument("--json", action="store_true", help="print the manifests as JSON instead of a table")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from placebench.datasets.manifest import list_manifests

    manifests = list_manifests()
    if args.json:
        print(json.dumps([m.model_dump(mode="json") for m in manifests], indent=2, ensure_ascii=False))
        return 0
    rows = []
    for m in manifests:
        parts = [s.name for s in m.splits] or [r.name for r in m.routes] or [t.name for t in m.traverses]
        rows.append([m.name, m.title, ", ".join(parts), m.count_summary(), m.ground_truth_summary()])
    print(format_table(["name", "title", "traverses/splits/routes", "counts", "ground truth"], rows))
    return 0
