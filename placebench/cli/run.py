"""``placebench run``: evaluate a registered localizer on an environment and write a Report.

::

    placebench run LOCALIZER --env ID [--env-arg KEY=VALUE]... [--arg KEY=VALUE]... --out DIR
                   [--protocol full|random-starts] [--episodes N] [--seed S]
                   [--num-envs N] [--vectorization-mode sync|async] [--no-progress] [--sealed]

``--env-arg`` values go to the environment (``gymnasium.make(ID, **kwargs)``), ``--arg`` values to the
localizer's constructor. Each VALUE is parsed as a JSON literal when it is one (``3``, ``0.5``, ``true``,
``null``, ``[64, 64]``, ``{"a": 1}``, ``"text"``), else taken as a plain string.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from placebench.errors import EnvConfigError


def parse_value(text: str) -> Any:
    """A command-line value: the JSON literal it spells, else the string itself."""
    try:
        return json.loads(text)
    except (json.JSONDecodeError, ValueError):
        return text


def parse_pairs(pairs: list[str] | None, option: str) -> dict[str, Any]:
    """``["k=v", ...]`` to a dict with :func:`parse_value` values; a malformed pair raises EnvConfigError."""
    out: dict[str, Any] = {}
    for pair in pairs or []:
        key, sep, value = pair.partition("=")
        key = key.strip()
        if not sep or not key or not key.isidentifier():
            raise EnvConfigError(f"{option} {pair!r} is not KEY=VALUE with KEY a Python identifier")
        if key in out:
            raise EnvConfigError(f"{option} {key!r} is given twice")
        out[key] = parse_value(value)
    return out


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    from placebench.env.core import PROTOCOLS
    from placebench.env.registration import DEFAULT_ENV_ID

    parser = subparsers.add_parser("run", help="evaluate a localizer and write a report",
                                   description="Evaluate a registered localizer on an environment id and write "
                                               "the Report (queries.csv, metadata.json, summary.json) to --out.")
    parser.add_argument("localizer", metavar="LOCALIZER", help="a registered localizer name "
                                                               "(see 'placebench localizers list')")
    parser.add_argument("--env", default=DEFAULT_ENV_ID, metavar="ID",
                        help=f"a registered environment id (default {DEFAULT_ENV_ID})")
    parser.add_argument("--env-arg", action="append", metavar="KEY=VALUE", dest="env_args",
                        help="an environment keyword argument (repeatable); VALUE is JSON where possible")
    parser.add_argument("--arg", action="append", metavar="KEY=VALUE", dest="args",
                        help="a localizer constructor argument (repeatable); VALUE is JSON where possible")
    parser.add_argument("--out", required=True, metavar="DIR", help="directory the report is written to")
    parser.add_argument("--protocol", choices=PROTOCOLS, default="full",
                        help="full: whole query traverse per episode (the paper); random-starts: sub-sequences "
                             "at hidden random offsets (set their length with --env-arg episode_length=N)")
    parser.add_argument("--episodes", type=int, default=1, metavar="N", help="episodes to score (default 1)")
    parser.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the first reset (default 0)")
    parser.add_argument("--num-envs", type=int, default=1, metavar="N",
                        help="run N environments as one Gymnasium vector env (default 1)")
    parser.add_argument("--vectorization-mode", choices=("sync", "async"), default="sync",
                        help="vector env mode when --num-envs > 1 (default sync)")
    parser.add_argument("--no-progress", action="store_true", help="do not show the progress bar")
    parser.add_argument("--sealed", action="store_true",
                        help="leaderboard run: the synthetic route's seed is drawn from OS entropy and recorded in "
                             "the report only after the run (passes sealed=true to the environment)")
    parser.set_defaults(func=run)
    return parser


def run(args: argparse.Namespace) -> int:
    from placebench.evaluation import evaluate, resolve_env_id
    from placebench.registry import create_localizer

    env_kwargs = parse_pairs(args.env_args, "--env-arg")
    if args.sealed:
        env_kwargs["sealed"] = True
    loc_kwargs = parse_pairs(args.args, "--arg")
    resolve_env_id(args.env)  # fail fast, before a slow localizer is built
    if "protocol" in env_kwargs:
        raise EnvConfigError("give the protocol with --protocol, not --env-arg protocol=...")
    localizer = create_localizer(args.localizer, **loc_kwargs)
    report = evaluate(localizer, args.env, protocol=args.protocol, episodes=args.episodes, seed=args.seed,
                      progress=not args.no_progress, num_envs=args.num_envs,
                      vectorization_mode=args.vectorization_mode, localizer_name=args.localizer, **env_kwargs)
    report.metadata["localizer"]["args"] = json.loads(json.dumps(loc_kwargs))
    path = report.save(args.out)
    s = report.summary
    print(f"{args.localizer} on {args.env} ({args.protocol}, {args.episodes} episode(s), {len(report)} frames): "
          f"precision {s['precision']:.3f}  recall {s['recall']:.3f}  recall_paper {s['recall_paper']:.3f}  "
          f"max_f1 {s['max_f1']:.3f}  auprc {s['auprc']:.3f}")
    print(f"report written to {path}")
    return 0
