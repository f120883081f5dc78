"""``placebench data describe NAME``: source, licence, layout, ground truth and load options of a dataset."""

from __future__ import annotations

import argparse


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser("describe", help="describe one dataset",
                              description="Describe a dataset: where to get it, its layout, ground truth, options.")
    p.add_argument("name", help="dataset name (see `placebench data list`)")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from placebench.datasets.loading import describe

    print(describe(args.name))
    return 0
