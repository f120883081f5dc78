"""``placebench score``: score predictions made elsewhere against an environment's ground truth.

::

    placebench score PREDICTIONS --env ID [--env-arg KEY=VALUE]... --name NAME --out DIR [--overwrite]
                     [--format placebench|vprbench]

Writes a normal report (same metrics, same leaderboard) marked as scored from predictions: causality and
latency are not measured (:mod:`placebench.scoring`; the formats: :mod:`placebench.predictions`). ``--out``
is checked before the file is read, and the report is saved as ``placebench run`` saves one
(:func:`placebench.report_rescue.save_report`: a refused save goes to a fallback folder, never lost).
"""

from __future__ import annotations

import argparse

from placebench.errors import EnvConfigError


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    from placebench.cli.run import _directory
    from placebench.env.registration import DEFAULT_ENV_ID
    from placebench.predictions import FORMATS

    parser = subparsers.add_parser("score", help="score predictions made elsewhere and write a report",
                                   description="Score predictions made elsewhere (a placebench CSV or score "
                                               "matrix, or VPR-Bench's precomputed_data_corrected.npy) against an "
                                               "environment's ground truth under the full protocol, and write the "
                                               "Report to --out, marked as scored from predictions (causality and "
                                               "latency not measured).")
    parser.add_argument("predictions", metavar="PREDICTIONS", help="the predictions file")
    parser.add_argument("--env", default=DEFAULT_ENV_ID, metavar="ID",
                        help=f"a registered environment id (default {DEFAULT_ENV_ID})")
    parser.add_argument("--env-arg", action="append", metavar="KEY=VALUE", dest="env_args",
                        help="an environment keyword argument (repeatable), as for 'placebench run'")
    parser.add_argument("--name", required=True, help="the method's name in the report and the leaderboard")
    parser.add_argument("--out", required=True, metavar="DIR", type=_directory,
                        help="directory the report is written to (checked before the file is read)")
    parser.add_argument("--overwrite", action="store_true", help="replace a report already in --out")
    parser.add_argument("--format", choices=tuple(FORMATS), default="placebench",
                        help="; ".join(f"{k}: {v}" for k, v in FORMATS.items()) + " (default placebench)")
    parser.set_defaults(func=score)
    return parser


def score(args: argparse.Namespace) -> int:
    from placebench.cli.output import check_report_dir
    from placebench.cli.run import parse_pairs
    from placebench.errors import ReportSaveError
    from placebench.report_rescue import save_report
    from placebench.scoring import score_predictions

    env_kwargs = parse_pairs(args.env_args, "--env-arg")
    if "protocol" in env_kwargs:
        raise EnvConfigError("predictions are scored under the full protocol; do not pass --env-arg protocol=...")
    out = check_report_dir(args.out, overwrite=args.overwrite)
    report = score_predictions(args.predictions, args.env, name=args.name, format=args.format,
                               env_kwargs=env_kwargs)
    s = report.summary
    print(f"{args.name} (scored from {args.format} predictions) on {args.env} ({len(report)} queries): "
          f"precision {s['precision']:.3f}  recall {s['recall']:.3f}  max_f1 {s['max_f1']:.3f}  "
          f"auprc {s['auprc']:.3f}  (causality and latency not measured)", flush=True)
    try:
        path = save_report(report, out)
    except ReportSaveError as exc:
        if exc.rescued is None:
            print(exc.summary_json, flush=True)
        raise
    print(f"report written to {path}")
    return 0


__all__ = ["add_parser", "score"]
