"""``placebench``: the command-line entry point.

Subcommands are data: :data:`CORE_COMMANDS` maps a name to the module that defines it, and packages add
more through the entry-point group ``placebench.commands`` (``baselines`` adds ``train`` and
``reproduce`` this way, so the core never imports torch). Each command module provides
``add_parser(subparsers) -> argparse.ArgumentParser`` and sets ``func`` on its parser: a callable taking
the parsed namespace and returning the exit status.

Errors are reported here, for every command, in one line on stderr (``placebench CMD: error: ...``), plus
any notes the command attached to the exception (PEP 678 ``__notes__``); ``--debug`` (before or after the
command name) adds the traceback. Exit status: 0 success, 2 bad input (a
:class:`~placebench.errors.PlacebenchError`, or an argparse usage error), 1 a run stopped by its
localizer or environment (:class:`~placebench.errors.EvaluationInterrupted`), a finished run whose report
its folder refused (:class:`~placebench.errors.ReportSaveError`: saved elsewhere, the message says where) or
any other unexpected exception (a plugin's bug), 130 Ctrl-C.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
import traceback
import warnings
from collections.abc import Callable, Iterator, Sequence
from importlib.metadata import EntryPoint, entry_points

from placebench.errors import EvaluationInterrupted, MissingDependencyError, PlacebenchError, ReportSaveError
from placebench.extras import is_missing_dependency, missing_module_error

CORE_COMMANDS: dict[str, str] = {
    "data": "placebench.cli.data",
    "localizers": "placebench.cli.localizers",
    "run": "placebench.cli.run",
    "score": "placebench.cli.score",
    "leaderboard": "placebench.cli.leaderboard",
    "compare": "placebench.cli.compare",
    "new-localizer": "placebench.cli.new_localizer",
    "sweep": "placebench.cli.sweep",
    "extract": "placebench.cli.extract",
}

DESCRIPTION = ("A benchmark for visual place recognition and scene recognition: evaluate localizers on "
               "Gymnasium environments, write reports, rank them.")

#: exit statuses (see the module docstring)
EXIT_BAD_INPUT, EXIT_FAILED, EXIT_INTERRUPTED = 2, 1, 130

_RST_ROLE = re.compile(r":[a-z]+(?::[a-z]+)?:`~?([^`<]*?)(?:\s*<[^>]*>)?`")
_RST_LITERAL = re.compile(r"``(.+?)``")


def plain_text(text: str) -> str:
    """``text`` without reStructuredText markup (docstrings reused as help): ````x```` and
    ``:func:`x``` become ``x`` (``~a.b.c`` becomes ``c``)."""
    text = _RST_ROLE.sub(lambda m: m.group(1).rsplit(".", 1)[-1] if m.group(0).count("~") else m.group(1), text)
    return _RST_LITERAL.sub(r"\1", text)


class PlainArgumentParser(argparse.ArgumentParser):
    """An ArgumentParser whose help and usage carry no reST markup (every (sub)command parser is one)."""

    def format_help(self) -> str:
        return plain_text(super().format_help())

    def format_usage(self) -> str:
        return plain_text(super().format_usage())


def _command_modules() -> dict[str, object]:
    modules: dict[str, object] = {}
    for name, module in CORE_COMMANDS.items():
        try:
            modules[name] = importlib.import_module(module)
        except ModuleNotFoundError as exc:
            if exc.name != module:
                raise
    for ep in entry_points(group="placebench.commands"):
        modules.setdefault(ep.name, ep)
    return modules


def _subparsers(parser: argparse.ArgumentParser) -> Iterator[argparse.ArgumentParser]:
    """Every parser below ``parser`` (subcommands, their subcommands...), each once."""
    seen: set[int] = set()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                if id(sub) not in seen:
                    seen.add(id(sub))
                    yield sub
                    yield from _subparsers(sub)


def build_parser() -> argparse.ArgumentParser:
    from placebench import __version__

    parser = PlainArgumentParser(prog="placebench", description=DESCRIPTION)
    parser.add_argument("--version", action="version", version=f"placebench {__version__}")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=PlainArgumentParser)
    sub.required = True
    for name, mod in _command_modules().items():
        if hasattr(mod, "load"):  # an entry point: load it only now
            ep = mod
            try:
                mod = ep.load()
            except Exception as exc:  # a broken plugin must not take the whole command line down
                if isinstance(exc, ModuleNotFoundError) and is_missing_dependency(ep, exc):
                    # it needs a package not installed here (torch): listed, and says what to install when used
                    _add_unavailable(sub, name, missing_module_error(f"command {name!r}", ep, exc))
                    continue
                warnings.warn(f"placebench: command {name!r} from entry point {ep.value!r} failed to load "
                              f"({type(exc).__name__}: {exc}); it is left out", RuntimeWarning, stacklevel=2)
                continue
            added = mod.add_parser(sub)  # type: ignore[attr-defined]
            added = added if isinstance(added, argparse.ArgumentParser) else sub.choices.get(name)
            if added is not None:
                _guard_missing_modules(added, name, ep)
            continue
        mod.add_parser(sub)  # type: ignore[attr-defined]
    for command in _subparsers(parser):  # --debug after the command name too (never overrides a given one)
        if "--debug" not in command._option_string_actions:
            command.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                                 help="show the traceback of an error")
    return parser


def _add_unavailable(sub: argparse._SubParsersAction, name: str, error: MissingDependencyError) -> None:
    """List command ``name`` although its module cannot be imported here; using it raises ``error``."""
    p = sub.add_parser(name, help=f"(unavailable: {error})", description=str(error))
    p.add_argument("args", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)

    def unavailable(args: argparse.Namespace) -> int:
        raise error

    p.set_defaults(func=unavailable)


def _guard_missing_modules(parser: argparse.ArgumentParser, name: str, ep: EntryPoint) -> None:
    """Wrap every ``func`` default of a plugin command's parser tree so that a module it imports lazily and
    that is not installed (torch for ``train``) fails as one :class:`MissingDependencyError` line."""
    func = parser._defaults.get("func")
    if func is not None:
        def guarded(args: argparse.Namespace, _func: Callable[[argparse.Namespace], int] = func) -> int:
            try:
                return _func(args)
            except ModuleNotFoundError as exc:
                if isinstance(exc, PlacebenchError):
                    raise
                raise missing_module_error(f"command {name!r}", ep, exc) from exc

        parser.set_defaults(func=guarded)
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for child in dict.fromkeys(action.choices.values()):  # aliases map to the same parser
                _guard_missing_modules(child, name, ep)


def _notes(exc: BaseException) -> list[str]:
    return [str(n) for n in getattr(exc, "__notes__", None) or ()]


def report_error(command: str, exc: BaseException, *, debug: bool, headline: str) -> None:
    """Print ``placebench COMMAND: HEADLINE`` and the exception's notes to stderr (the traceback first
    under ``debug``)."""
    from placebench.display import printable

    if debug:
        traceback.print_exception(type(exc), exc, exc.__traceback__)
    print(f"placebench {command}: {printable(headline)}", file=sys.stderr)  # names in it may hold escapes
    for note in _notes(exc):
        print(f"placebench {command}: {printable(note)}", file=sys.stderr)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    debug = bool(getattr(args, "debug", False))
    hint = "" if debug else " (--debug shows the traceback)"
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt as exc:
        report_error(args.command, exc, debug=debug, headline=str(exc) or "interrupted (Ctrl-C)")
        return EXIT_INTERRUPTED
    except EvaluationInterrupted as exc:
        report_error(args.command, exc, debug=debug, headline=f"error: {exc}{hint}")
        return EXIT_FAILED
    except ReportSaveError as exc:  # the work is done and kept elsewhere: a failure, not bad input
        report_error(args.command, exc, debug=debug, headline=f"error: {exc}")
        return EXIT_FAILED
    except PlacebenchError as exc:
        report_error(args.command, exc, debug=debug, headline=f"error: {exc}")
        return EXIT_BAD_INPUT
    except Exception as exc:  # not placebench's own: a plugin's (or placebench's) bug, said in one line
        report_error(args.command, exc, debug=debug,
                     headline=f"error: unexpected {type(exc).__name__}: {str(exc) or '(no message)'}{hint}")
        return EXIT_FAILED


if __name__ == "__main__":
    sys.exit(main())
