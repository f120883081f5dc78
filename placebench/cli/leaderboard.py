"""``placebench leaderboard RUN_DIR... [--format markdown|csv] [--sort COLUMN] [--bootstrap N] [--plot FILE.png]
[--html DIR] [--skip-invalid]``.

Output paths (``--plot``, ``--output``, ``--html``) and the plot metric are checked before any run is loaded,
so a bad one fails before anything is printed.
"""

from __future__ import annotations

import argparse
import sys
import warnings


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    from placebench.leaderboard_table import DEFAULT_BOOTSTRAP, DEFAULT_SORT

    p = subparsers.add_parser(
        "leaderboard", help="merge saved runs into one ranked table (and plots)",
        description="Merge saved run directories (written by `placebench run`) into one table: a row per "
                    "localizer configuration x environment definition (runs on other route seeds are folded "
                    "into one row: mean, std, 95% interval; byte-identical runs counted as duplicates), ranked "
                    "only within groups that share the dataset fingerprint (for a generated route: its "
                    "generator inputs, not its seed), ground-truth rule and protocol (column 'group'; 'note' "
                    "says what differs). See docs/comparisons.md.")
    p.add_argument("runs", nargs="+", metavar="RUN_DIR", help="report directories, or folders holding them")
    p.add_argument("--format", choices=("markdown", "csv"), default="markdown", help="output format (markdown)")
    p.add_argument("--sort", default=None, metavar="COLUMN",
                   help=f"column to rank by within each group (default {DEFAULT_SORT}, or the first of --metrics "
                        f"when {DEFAULT_SORT} is not among them)")
    p.add_argument("--metrics", default=None, metavar="NAME[,NAME...]",
                   help="comma-separated metric names to show (default: the standard set); also latency "
                        "columns in ms: step_ms_p50, step_ms_p90 and <part>_ms_p50/_p90 for the parts "
                        "preprocess, network, search, matching")
    p.add_argument("--bootstrap", type=_resamples, default=DEFAULT_BOOTSTRAP, metavar="N",
                   help=f"resamples of each 95%% interval (default {DEFAULT_BOOTSTRAP}; 0: no intervals): over "
                        "the queries for a row of one run, over the runs for a row of several; fixed seed")
    p.add_argument("--plot", default=None, metavar="FILE.png",
                   help="also write a figure: PR curves and max-F1 against step latency (p50) per group, and a "
                        "bar chart of --plot-metric")
    p.add_argument("--plot-metric", default=None, metavar="NAME", help="metric of the bar chart (default: --sort)")
    p.add_argument("--recall", choices=("standard", "paper"), default="standard",
                   help="recall on the PR curves' x axis (default: standard)")
    p.add_argument("--html", default=None, metavar="DIR",
                   help="also write the leaderboard as a static web site into DIR (index.html, its assets and "
                        "figures; no request to any other host): a sortable table per group with the numbers "
                        "of --format csv, row details, PR and accuracy-vs-latency plots (docs/leaderboard_html.md)")
    p.add_argument("--html-title", default="placebench leaderboard", metavar="TEXT", help="the --html page's title")
    p.add_argument("--output", "-o", default=None, metavar="FILE", help="write the table here instead of stdout")
    p.add_argument("--skip-invalid", action="store_true",
                   help="rank the runs that load and list the others on stderr, one line each with the reason "
                        "(default: one invalid run fails the command, naming it)")
    p.add_argument("--include-incomplete", action="store_true",
                   help="rank partial reports too (runs that stopped early); by default they are an error")
    p.set_defaults(func=run)
    return p


def _resamples(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number of resamples (0 or more)")
    return value


def run(args: argparse.Namespace) -> int:
    from placebench.atomic import check_writable_target
    from placebench.display import printable
    from placebench.errors import InvalidRunError
    from placebench.leaderboard_table import DEFAULT_SORT, build_table, load_runs, to_csv, to_markdown
    from placebench.metrics import get_metric

    metrics = [m.strip() for m in args.metrics.split(",") if m.strip()] if args.metrics else None
    if args.sort is None:  # rank by a column that is shown: --metrics precision,recall sorts by precision
        args.sort = metrics[0] if metrics and DEFAULT_SORT not in metrics else DEFAULT_SORT
    for option, path in (("--output", args.output), ("--plot", args.plot)):  # before any work is lost
        if path is not None:
            check_writable_target(path, what=option)
    if args.html is not None:
        from placebench.site import check_site_folder

        check_site_folder(args.html)
    if args.plot:
        from placebench.plots import leaderboard_figure

        get_metric(args.plot_metric or args.sort)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            runs = load_runs(args.runs, skip_invalid=args.skip_invalid)
        except InvalidRunError as exc:
            raise InvalidRunError(exc.run, f"{exc}; --skip-invalid ranks the other runs") from None
        finally:
            for w in caught:
                print(f"placebench leaderboard: {printable(w.message)}", file=sys.stderr)
    table = build_table(runs, metrics=metrics, sort=args.sort, include_incomplete=args.include_incomplete,
                        bootstrap=args.bootstrap)
    text = to_markdown(table) if args.format == "markdown" else to_csv(table)
    if args.output:
        from placebench.atomic import atomic_write

        atomic_write(args.output, text)
    else:
        sys.stdout.write(text)
    if args.plot:
        metric = args.plot_metric or args.sort
        path = leaderboard_figure(runs, table, args.plot, metric=metric, recall=args.recall)
        print(f"placebench leaderboard: wrote {path}", file=sys.stderr)
    if args.html is not None:
        from placebench.site import write_site

        index = write_site(runs, table, args.html, sort=args.sort, sources=args.runs, recall=args.recall,
                           title=args.html_title)
        print(f"placebench leaderboard: wrote {index}", file=sys.stderr)
    return 0
