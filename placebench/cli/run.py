"""``placebench run``: evaluate a registered localizer on an environment and write a Report.

::

    placebench run LOCALIZER --env ID [--env-arg KEY=VALUE]... [--arg KEY=VALUE]... --out DIR [--overwrite]
                   [--protocol full|random-starts] [--episodes N] [--reset-seed S]
                   [--num-envs N] [--vectorization-mode sync|async] [--no-progress] [--sealed] [--debug]

``--env-arg`` values go to the environment (``gymnasium.make(ID, **kwargs)``), ``--arg`` values to the
localizer's constructor.

Two seeds, two meanings: ``--env-arg seed=N`` chooses the synthetic route (``placebench/Synthetic-v0``
renders route ``N``: another world, database and query, so runs with different ``N`` are independent
samples of the benchmark); ``--reset-seed S`` seeds the first ``env.reset`` only, i.e. the hidden starts of
``random-starts`` episodes (under ``full`` every episode starts at frame 0, so it changes nothing).
``--seed S`` is the deprecated spelling of ``--reset-seed S`` (it warns and does what it always did).

Each VALUE is a JSON literal (``3``, ``0.5``, ``true``, ``null``, ``[64, 64]``, ``{"a": 1}``, ``"text"``)
or a *bare word*, taken as a string (see :func:`parse_value`); anything else is refused, naming the key,
instead of silently becoming a string.

``--out`` is checked before anything is built: it must be creatable and writable, and must not hold a
report unless ``--overwrite`` is given. A run that stops early (its localizer raised, or Ctrl-C) saves
the frames scored so far there as a partial report marked incomplete; with ``--overwrite``, an earlier
report in ``--out`` is kept and the partial report goes to ``DIR.incomplete`` beside it. A report that
``--out`` refuses when the run ends (disk full, folder made read-only, locked by another writer) is saved
into a fallback folder instead (:func:`placebench.report_rescue.save_report`): one line says where and how
to move it, the exit status is 1, and if no fallback takes it the summary is printed on stdout as JSON.
"""

from __future__ import annotations

import argparse
import json
import math
import re
from pathlib import Path
from typing import Any

from placebench.errors import EnvConfigError

#: a bare word: what a value that is not JSON may be to be taken as a string
BARE_WORD = re.compile(r"[A-Za-z_~/.][A-Za-z0-9_.~/:+@-]*")
#: spellings of JSON constants from other languages: refused, never taken as strings (``True`` would be truthy)
_NOT_JSON_CONSTANTS = {"true": "true", "false": "false", "null": "null", "none": "null", "nan": None, "inf": None,
                       "infinity": None, "-inf": None, "-infinity": None, "undefined": "null"}


def _no_constant(name: str) -> Any:
    raise ValueError(f"{name} is not a JSON number")


class _Overflow(ValueError):
    """A JSON number beyond float's range (``1e400``): Python would read it as infinity."""


def _finite_float(text: str) -> float:
    value = float(text)
    if not math.isfinite(value):
        raise _Overflow(text)
    return value


def parse_value(text: str, where: str = "VALUE") -> Any:
    """A command-line value: the JSON literal it spells, else a bare word as a string.

    A *bare word* matches ``[A-Za-z_~/.][A-Za-z0-9_.~/:+@-]*`` and holds at least one letter (``day_left``,
    ``placebench/Synthetic-v0``, ``/data/gardens_point``, ``~/runs/x.pt``); the Python / JavaScript
    spellings of JSON constants (``True``, ``False``, ``None``, ``NaN``, ``inf``, ``undefined``, any case)
    are not bare words. Anything else (``[32, 64`` with its bracket unclosed, ``1,2``, ``.5``, an empty
    value, a space) raises :class:`EnvConfigError` naming ``where``: give strings with other characters
    as JSON strings (``'KEY="a b"'``). JSON's ``NaN``/``Infinity`` extensions are refused too, and so is a
    number beyond float's range (``1e400``, which Python reads as infinity).
    """
    try:
        return json.loads(text, parse_constant=_no_constant, parse_float=_finite_float)
    except _Overflow as exc:
        raise EnvConfigError(f"{where}: {text!r} holds the number {exc} beyond float's range (it would be read as "
                             "infinity); JSON has no NaN or infinity") from None
    except ValueError as exc:
        error = exc
    if not text.strip():
        raise EnvConfigError(f"{where}: an empty value; give '\"\"' for an empty string")
    lowered = text.strip().lower()
    if lowered in _NOT_JSON_CONSTANTS:
        spelled = _NOT_JSON_CONSTANTS[lowered]
        fix = f"JSON spells it {spelled}" if spelled else "JSON has no NaN or infinity"
        raise EnvConfigError(f"{where}: {text!r} is not JSON ({fix}); give '\"{text}\"' for the string")
    if BARE_WORD.fullmatch(text) and any(c.isalpha() for c in text):
        return text
    reason = str(error).split(":")[0] if not isinstance(error, json.JSONDecodeError) else error.msg
    raise EnvConfigError(f"{where}: {text!r} is neither JSON ({reason}) nor a bare word "
                         "([A-Za-z_~/.][A-Za-z0-9_.~/:+@-]* with a letter); write a string with other characters "
                         f"as JSON, e.g. '\"{text}\"'")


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
        out[key] = parse_value(value, f"{option} {key}")
    return out


def _int_at_least(minimum: int) -> Any:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected an integer >= {minimum}, got {value}")
        return value

    parse.__name__ = f"integer >= {minimum}"
    return parse


def _directory(text: str) -> str:
    if not text.strip():
        raise argparse.ArgumentTypeError("expected a directory, got an empty path")
    return text


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    from placebench.env.core import PROTOCOLS
    from placebench.env.registration import DEFAULT_ENV_ID

    parser = subparsers.add_parser("run", help="evaluate a localizer and write a report",
                                   description="Evaluate a registered localizer on an environment id and write "
                                               "the Report (queries.csv, metadata.json, summary.json) to --out. "
                                               "A run that stops early keeps the frames scored so far there, "
                                               "as a report marked incomplete. Seeds: --env-arg seed=N chooses "
                                               "the synthetic route (each N another route: a sample of the "
                                               "benchmark); --reset-seed S only seeds the first reset (the "
                                               "hidden starts of random-starts episodes).")
    parser.add_argument("localizer", metavar="LOCALIZER", help="a registered localizer name "
                                                               "(see 'placebench localizers list')")
    parser.add_argument("--env", default=DEFAULT_ENV_ID, metavar="ID",
                        help=f"a registered environment id (default {DEFAULT_ENV_ID})")
    parser.add_argument("--env-arg", action="append", metavar="KEY=VALUE", dest="env_args",
                        help="an environment keyword argument (repeatable), e.g. seed=3 (the synthetic route "
                             "to render) or preset=hard; VALUE is JSON or a bare word (a string of letters, "
                             "digits and _.-/~:+@)")
    parser.add_argument("--arg", action="append", metavar="KEY=VALUE", dest="args",
                        help="a localizer constructor argument (repeatable); VALUE as for --env-arg")
    parser.add_argument("--out", required=True, metavar="DIR", type=_directory,
                        help="directory the report is written to (checked before the run starts)")
    parser.add_argument("--overwrite", action="store_true", help="replace a report already in --out")
    parser.add_argument("--protocol", choices=PROTOCOLS, default="full",
                        help="full: whole query traverse per episode (the paper); random-starts: sub-sequences "
                             "at hidden random offsets (set their length with --env-arg episode_length=N)")
    parser.add_argument("--episodes", type=_int_at_least(1), default=1, metavar="N",
                        help="episodes to score (default 1)")
    parser.add_argument("--reset-seed", type=_int_at_least(0), default=None, metavar="S",
                        help="seed of the first env.reset, >= 0 (default 0): where random-starts episodes begin; "
                             "it does not change the route (that is --env-arg seed=N, the synthetic route's "
                             "seed) and changes nothing under --protocol full")
    parser.add_argument("--seed", type=_int_at_least(0), default=None, metavar="S", dest="old_seed",
                        help="deprecated spelling of --reset-seed (the route is --env-arg seed=N)")
    parser.add_argument("--num-envs", type=_int_at_least(1), default=1, metavar="N",
                        help="run N environments as one Gymnasium vector env (default 1)")
    parser.add_argument("--vectorization-mode", choices=("sync", "async"), default="sync",
                        help="vector env mode when --num-envs > 1 (default sync)")
    parser.add_argument("--no-progress", action="store_true", help="do not show the progress bar "
                                                                    "(TQDM_DISABLE=1 also hides it)")
    parser.add_argument("--sealed", action="store_true",
                        help="leaderboard run: the synthetic route's seed is drawn from OS entropy and recorded in "
                             "the report only after the run (passes sealed=true to the environment)")
    parser.set_defaults(func=run)
    return parser


def add_note(exc: BaseException, note: str) -> None:
    """Attach a PEP 678 note (printed by ``placebench.cli.main`` under the error line; Python 3.10 too)."""
    if hasattr(exc, "add_note"):
        exc.add_note(note)
    else:  # pragma: no cover - Python 3.10
        exc.__notes__ = [*getattr(exc, "__notes__", []), note]  # type: ignore[attr-defined]


def _keep_partial(exc: Any, out: Path, had_report: bool, loc_kwargs: dict[str, Any]) -> None:
    """Save a stopped run's partial report (if it scored any frame) and say where, as a note on ``exc``."""
    from placebench.cli.output import holds_report
    from placebench.errors import ReportSaveError
    from placebench.report_rescue import save_report

    report = exc.partial_report
    if report is None:
        add_note(exc, "no frame was scored, so no report was written")
        return
    target = out
    if had_report:  # --overwrite replaces an earlier report only with a complete one
        target = Path(str(out.resolve()) + ".incomplete")
        if target.is_dir() and holds_report(target):
            try:
                from placebench.report import Report

                if Report.load(target).complete:
                    add_note(exc, f"{out} keeps its earlier report; the partial report was not written "
                                  f"({target} holds a complete report)")
                    return
            except Exception:  # unreadable: a stale partial save, replaced below
                pass
    report.metadata["localizer"]["args"] = json.loads(json.dumps(loc_kwargs))
    try:
        save_report(report, target)
    except ReportSaveError as save_error:
        add_note(exc, f"{len(report)} frames were scored before it, but {save_error}")
        if save_error.rescued is None:
            print(save_error.summary_json)
        return
    kept = f"; {out} keeps its earlier report" if had_report else ""
    add_note(exc, f"the {len(report)} frames scored before it were saved to {target} as a partial report "
                  f"(marked incomplete; the leaderboard ranks it only with --include-incomplete){kept}")


def _reset_seed(args: argparse.Namespace) -> int:
    """``--reset-seed``, or the deprecated ``--seed`` (with a warning on stderr), default 0."""
    old = getattr(args, "old_seed", None)
    if old is None:
        return 0 if args.reset_seed is None else args.reset_seed
    if args.reset_seed is not None:
        raise EnvConfigError("--seed is the deprecated spelling of --reset-seed; give --reset-seed alone")
    import sys

    print(f"placebench run: warning: --seed is deprecated: it seeds the first reset (where random-starts episodes "
          f"begin), not the route; spell it --reset-seed {old}, and choose the synthetic route with --env-arg "
          f"seed=N", file=sys.stderr)
    return int(old)


def run(args: argparse.Namespace) -> int:
    from placebench.cli.output import check_report_dir, holds_report
    from placebench.errors import EvaluationCancelled, EvaluationInterrupted, ReportSaveError
    from placebench.evaluation import evaluate, resolve_env_id
    from placebench.registry import create_localizer
    from placebench.report_rescue import save_report

    env_kwargs = parse_pairs(args.env_args, "--env-arg")
    reset_seed = _reset_seed(args)
    if args.sealed:
        env_kwargs["sealed"] = True
    loc_kwargs = parse_pairs(args.args, "--arg")
    if "protocol" in env_kwargs:
        raise EnvConfigError("give the protocol with --protocol, not --env-arg protocol=...")
    out = check_report_dir(args.out, overwrite=args.overwrite)  # before anything slow: results are never lost
    had_report = out.is_dir() and holds_report(out)
    resolve_env_id(args.env)  # fail fast, before a slow localizer is built
    localizer = create_localizer(args.localizer, **loc_kwargs)
    try:
        report = evaluate(localizer, args.env, protocol=args.protocol, episodes=args.episodes, reset_seed=reset_seed,
                          progress=not args.no_progress, num_envs=args.num_envs,
                          vectorization_mode=args.vectorization_mode, localizer_name=args.localizer, **env_kwargs)
    except (EvaluationInterrupted, EvaluationCancelled) as exc:
        _keep_partial(exc, out, had_report, loc_kwargs)
        raise
    report.metadata["localizer"]["args"] = json.loads(json.dumps(loc_kwargs))
    s = report.summary
    print(f"{args.localizer} on {args.env} ({args.protocol}, {args.episodes} episode(s), {len(report)} frames): "
          f"precision {s['precision']:.3f}  recall {s['recall']:.3f}  recall_paper {s['recall_paper']:.3f}  "
          f"max_f1 {s['max_f1']:.3f}  auprc {s['auprc']:.3f}", flush=True)
    try:
        path = save_report(report, out)  # a refused save goes to a fallback folder, never lost
    except ReportSaveError as exc:
        if exc.rescued is None:  # nowhere to save it: the figures at least survive on stdout
            print(exc.summary_json, flush=True)
        raise
    print(f"report written to {path}")
    return 0


__all__ = ["BARE_WORD", "add_note", "add_parser", "parse_pairs", "parse_value", "run"]
