"""``placebench sweep SPEC.toml --out DIR``: a grid of runs as Ray tasks; ``placebench sweep --status DIR``.

::

    placebench sweep SPEC.toml --out DIR [--address ADDR] [--num-cpus N] [--cpus-per-cell N]
                     [--max-parallel N] [--max-retries N] [--extract-shards N] [--overwrite] [--no-progress]
    placebench sweep --status DIR

Exit status: 0 when every cell is done, 1 when some failed (they are listed), 2 for a bad spec or engine, 130
when interrupted (Ctrl-C; rerun to resume). ``--status`` exits 1 when a cell failed.
"""

from __future__ import annotations

import argparse
import sys


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "sweep", help="run a grid of localizer x env x protocol x route cells on Ray",
        description="Run every cell of the grid SPEC.toml ([fixed] values, [axes] alternatives) as a Ray task, "
                    "each writing its report to DIR/<cell id>/; DIR/sweep.json records the cells' states and "
                    "the engine, DIR/leaderboard.md and DIR/leaderboard.png summarise ([output] html = true: also "
                    "the web site DIR/site/). A rerun skips the cells "
                    "whose report is complete. Seeds: the axis \"env_args.seed\" varies the synthetic route "
                    "(each value another route: a sample); reset_seed only seeds the first reset (where "
                    "random-starts episodes begin; nothing under full), and seed is its deprecated spelling. "
                    "Needs Ray: pip install 'placebench[ray]'.")
    p.add_argument("spec", nargs="?", metavar="SPEC.toml", help="the sweep spec (TOML)")
    p.add_argument("--out", metavar="DIR", help="sweep directory (reports, sweep.json, leaderboard)")
    p.add_argument("--status", metavar="DIR", help="print the done / running / failed cells of a sweep and exit")
    p.add_argument("--address", default=None, metavar="ADDR",
                   help="an existing Ray cluster: 'auto', 'ray://host:port' or host:port (default: start a local "
                        "Ray instance)")
    p.add_argument("--num-cpus", type=int, default=None, metavar="N",
                   help="CPUs of the local Ray instance (default: all of this machine's)")
    p.add_argument("--cpus-per-cell", type=int, default=1, metavar="N",
                   help="CPUs (and threads) per cell (default 1)")
    p.add_argument("--max-parallel", type=int, default=None, metavar="N",
                   help="cells in flight at once (default: cluster CPUs / --cpus-per-cell)")
    p.add_argument("--max-retries", type=int, default=2, metavar="N",
                   help="retries of a cell whose worker process died (default 2)")
    p.add_argument("--extract-shards", type=int, default=None, metavar="N",
                   help="extract each distinct database's descriptors first as N Ray tasks (localizers "
                        "implementing extract/store_descriptors)")
    p.add_argument("--overwrite", action="store_true", help="rerun every cell, even those already done")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run, _parser=p)
    return p


def run(args: argparse.Namespace) -> int:
    from placebench.errors import EnvConfigError

    if args.status is not None:
        if args.spec is not None or args.out is not None:
            raise EnvConfigError("--status DIR takes no SPEC.toml and no --out")
        from placebench.errors import FolderLockedError
        from placebench.sweep.runner import lock_sweep
        from placebench.sweep.state import SweepState, status_text

        state = SweepState.load(args.status)
        try:  # no driver holds the folder: fold its log into sweep.json, so the file is the whole picture
            with lock_sweep(args.status):
                SweepState.load(args.status).save(touch=False)
        except (FolderLockedError, OSError):  # a sweep is running (it writes sweep.json itself) or read-only
            pass
        sys.stdout.write(status_text(state))
        return 1 if state.counts()["failed"] else 0
    if args.spec is None or args.out is None:
        args._parser.error("give SPEC.toml and --out DIR (or --status DIR)")
    from placebench.sweep.engine import EngineConfig, ray_module
    from placebench.sweep.runner import run_sweep
    from placebench.sweep.spec import load_spec

    spec = load_spec(args.spec)
    ray_module(args.address)  # say how to install Ray before anything else is done
    config = EngineConfig(address=args.address, num_cpus=args.num_cpus, cpus_per_cell=args.cpus_per_cell,
                          max_parallel=args.max_parallel, max_retries=args.max_retries)
    try:
        result = run_sweep(spec, args.out, config, overwrite=args.overwrite, shards=args.extract_shards,
                           progress=not args.no_progress)
    except KeyboardInterrupt:
        print(f"placebench sweep: interrupted; the reports written so far are kept in {args.out}; rerun the same "
              "command to resume", file=sys.stderr)
        return 130
    counts = result.state.counts()
    print(f"placebench sweep: {len(spec.cells)} cells: {len(result.ran)} ran, {len(result.resumed)} already done, "
          f"{counts['failed']} failed; state in {result.state.path}")
    if result.leaderboard is not None:
        print(f"placebench sweep: wrote {result.leaderboard} and {result.plot}")
    if result.site is not None:
        print(f"placebench sweep: wrote the leaderboard site {result.site}")
    if result.failed:
        for cell_id, error in result.failed.items():
            print(f"  failed {cell_id}: {error}", file=sys.stderr)
        return 1
    return 0
