"""``placebench compare RUN_A RUN_B [--metric M] [--format text|json] [--resamples N] [--seed S]``.

B - A over the queries both runs scored, with a paired-bootstrap 95% interval and the fraction of resamples
in which B beats A (:func:`placebench.compare.paired_comparison`); runs over different queries or ground
truth are refused, naming what differs.
"""

from __future__ import annotations

import argparse
import json
import sys

from placebench.compare import DEFAULT_RESAMPLES, PairedComparison


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "compare", help="paired comparison of two runs: B - A with a bootstrap 95%% interval",
        description="Compare two saved runs over the same queries: the difference B - A of one metric, a "
                    "paired-bootstrap 95% percentile interval of it (the same resampled queries for both runs) "
                    "and the fraction of resamples in which B beats A. Runs over different queries, ground "
                    "truth or datasets are refused, naming what differs (docs/comparisons.md).")
    p.add_argument("run_a", metavar="RUN_A", help="report directory of run A")
    p.add_argument("run_b", metavar="RUN_B", help="report directory of run B")
    p.add_argument("--metric", default="max_f1", metavar="M", help="metric to compare (default max_f1)")
    p.add_argument("--format", choices=("text", "json"), default="text", help="output format (text)")
    p.add_argument("--resamples", type=int, default=DEFAULT_RESAMPLES, metavar="N",
                   help=f"bootstrap resamples (default {DEFAULT_RESAMPLES})")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the resampling (default 0)")
    p.set_defaults(func=run)
    return p


def format_text(c: PairedComparison, run_a: str, run_b: str, *, resamples: int, seed: int) -> str:
    """The comparison as a few plain lines (what :func:`run` prints for ``--format text``)."""
    width = max(len(run_a), len(run_b))
    lo, hi = c.ci95
    verdict = ("the interval holds 0: no difference shown at 95%" if lo <= 0.0 <= hi else
               "B is better at 95%" if (lo > 0) == _higher_is_better(c.metric) else "A is better at 95%")
    return (f"{c.metric} over {c.queries} paired queries (bootstrap: {resamples} resamples, seed {seed})\n"
            f"  A  {run_a:<{width}}  {c.a:.4f}\n"
            f"  B  {run_b:<{width}}  {c.b:.4f}\n"
            f"  B - A = {c.difference:+.4f}, 95% interval [{lo:+.4f}, {hi:+.4f}]; {verdict}\n"
            f"  B beats A in {100.0 * c.p_b_better:.1f}% of resamples\n")


def _higher_is_better(metric: str) -> bool:
    from placebench.metrics import get_metric

    return get_metric(metric).higher_is_better


def run(args: argparse.Namespace) -> int:
    from placebench.bootstrap import CURVE_METRICS
    from placebench.compare import paired_comparison
    from placebench.metrics import get_metric
    from placebench.report import Report

    get_metric(args.metric)  # an unknown name fails before any run is read
    a, b = Report.load(args.run_a), Report.load(args.run_b)
    c = paired_comparison(a, b, metric=args.metric, resamples=args.resamples, seed=args.seed)
    if args.metric in CURVE_METRICS:  # a curve cut at a localizer's own threshold is not a whole curve
        for which, run, report in (("A", args.run_a, a), ("B", args.run_b, b)):
            if report.curve_complete is not True:
                state = "unknown (a format-1 report)" if report.curve_complete is None else "not whole"
                print(f"placebench compare: note: run {which} ({run}): its PR curve is {state}: "
                      f"{int(report.summary['n_no_guess'])} abstentions name no candidate, so {args.metric} "
                      "stops at its own threshold (docs/answers.md)", file=sys.stderr)
    if args.format == "json":
        sys.stdout.write(json.dumps(c.to_dict(), allow_nan=False) + "\n")
    else:
        sys.stdout.write(format_text(c, args.run_a, args.run_b, resamples=args.resamples, seed=args.seed))
    return 0
