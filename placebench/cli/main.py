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
from collections.abc import Sequence
from importlib.metadata import entry_points

from placebench.errors import PlacebenchError

CORE_COMMANDS: dict[str, str] = {
    "data": "placebench.cli.data",
    "localizers": "placebench.cli.localizers",
    "run": "placebench.cli.run",
    "leaderboard": "placebench.cli.leaderboard",
    "sweep": "placebench.cli.sweep",
    "extract": "placebench.cli.extract",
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
            try:
                mod = mod.load()
            except Exception as exc:  # a broken plugin must not take the whole command line down
                warnings.warn(f"placebench: command {name!r} from entry point {mod.value!r} failed to load "
                              f"({type(exc).__name__}: {exc}); it is left out", RuntimeWarning, stacklevel=2)
                continue
        mod.add_parser(sub)  # type: ignore[attr-defined]
    return parser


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
