"""``placebench extract LOCALIZER --env ID [--env-arg K=V]... [--arg K=V]... --shards N``.

Extracts one database's descriptors as N Ray tasks and stores them in the localizer's descriptor cache (the
protocol: :mod:`placebench.sharded_extraction`), so a later ``placebench run`` / sweep cell with the same
localizer configuration and database extracts nothing.
"""

from __future__ import annotations

import argparse


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    from placebench.env.registration import DEFAULT_ENV_ID

    p = subparsers.add_parser(
        "extract", help="extract a database's descriptors into the cache as N Ray tasks",
        description="Extract the database descriptors of LOCALIZER on an environment as --shards Ray tasks and "
                    "merge them into the localizer's descriptor cache (identical to an unsharded build). Needs "
                    "Ray: pip install 'placebench[ray]'.")
    p.add_argument("localizer", metavar="LOCALIZER", help="a registered localizer name (or module:attribute)")
    p.add_argument("--env", default=DEFAULT_ENV_ID, metavar="ID", help=f"environment id (default {DEFAULT_ENV_ID})")
    p.add_argument("--env-arg", action="append", metavar="KEY=VALUE", dest="env_args",
                   help="an environment keyword argument (repeatable); VALUE is JSON where possible")
    p.add_argument("--arg", action="append", metavar="KEY=VALUE", dest="args",
                   help="a localizer constructor argument (repeatable); VALUE is JSON where possible")
    p.add_argument("--shards", type=int, required=True, metavar="N", help="number of Ray tasks")
    p.add_argument("--address", default=None, metavar="ADDR",
                   help="an existing Ray cluster ('auto', 'ray://host:port'); default: a local instance")
    p.add_argument("--num-cpus", type=int, default=None, metavar="N", help="CPUs of the local Ray instance")
    p.add_argument("--cpus-per-shard", type=int, default=1, metavar="N", help="CPUs (threads) per shard task")
    p.set_defaults(func=run)
    return p


def run(args: argparse.Namespace) -> int:
    from placebench.cli.run import parse_pairs
    from placebench.sharded_extraction import extract_sharded
    from placebench.sweep.cells import Cell
    from placebench.sweep.engine import EngineConfig, ray_module, start_engine
    from placebench.sweep.spec import check_cells

    ray_module(args.address)  # say how to install Ray before anything slow is done
    cell = Cell(localizer=args.localizer, args=parse_pairs(args.args, "--arg"), env=args.env,
                env_args=parse_pairs(args.env_args, "--env-arg"))
    check_cells([cell], source="placebench extract")
    engine = start_engine(EngineConfig(address=args.address, num_cpus=args.num_cpus,
                                       cpus_per_cell=args.cpus_per_shard))
    info = extract_sharded(cell.localizer, cell.args, cell.env, cell.env_args, shards=args.shards, engine=engine)
    print(f"placebench extract: {args.localizer} on {args.env}: {len(info['ranges'])} shard(s) "
          f"{info['ranges']} in {info['seconds']:.1f} s; descriptors cached in {info['path']}")
    return 0
