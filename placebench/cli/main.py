"""``placebench``: the command-line entry point.

Subcommands are data: :data:`CORE_COMMANDS` maps a name to the module that defines it, and packages add
more through the entry-point group ``placebench.commands`` (``baselines`` adds ``train`` and
``reproduce`` this way, so the core never imports torch). Each command module provides
``add_parser(subparsers) -> argparse.ArgumentParser`` and sets ``func`` on its parser: a callable taking
the parsed namespace and returning the exit status.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import warnings
from collections.abc import Callable, Sequence
from importlib.metadata import EntryPoint, entry_points

from placebench.errors import MissingDependencyError, PlacebenchError
from placebench.extras import is_missing_dependency, missing_module_error

CORE_COMMANDS: dict[str, str] = {
    "data": "placebench.cli.data",
    "localizers": "placebench.cli.localizers",
    "run": "placebench.cli.run",
    "leaderboard": "placebench.cli.leaderboard",
}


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


def build_parser() -> argparse.ArgumentParser:
    from placebench import __version__

    parser = argparse.ArgumentParser(prog="placebench", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"placebench {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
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


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except PlacebenchError as exc:
        print(f"placebench {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
