"""``medideform ...``: the command line. Each subcommand lives in its own module here.

A subcommand module defines ``register(subparsers)``, which adds its parser and sets
``func=callable(args) -> int`` on it. Errors a user can cause (``MedideformError``) are printed
as one line on stderr with exit code 2; Ctrl-C, SIGTERM and SIGHUP exit with 128 + the signal's
number after the command cleaned up (:mod:`medideform.cli.signals`).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import importlib.util
import sys

from medideform import __version__
from medideform.core.errors import MedideformError

_SUBCOMMANDS = (
    "info",
    "motions",
    "datasets",
    "animate",
    "gui",
    "weights",
    "learn",
    "transfer",
    "batch",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="medideform",
        description="Animate soft organs with S-Celestial coordinates.",
    )
    parser.add_argument("--version", action="version", version=f"medideform {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _SUBCOMMANDS:
        modname = f"medideform.cli.{name}"
        if importlib.util.find_spec(modname) is None:
            continue
        importlib.import_module(modname).register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        if args.command is None and "gui" in sub_names(parser):
            args = parser.parse_args(["gui", *(argv or [])])
        else:
            parser.print_help()
            return 2
    from medideform.cli.signals import interrupts_clean_up
    from medideform.session.blas import limit_blas_threads

    limit_blas_threads()  # once per process (the window's too): see medideform.session.blas

    # The window handles its own signals (an exception raised inside Qt's loop would abort).
    guard = contextlib.nullcontext() if args.command == "gui" else interrupts_clean_up()
    try:
        with guard:
            return int(args.func(args) or 0)
    except MedideformError as exc:
        print(f"medideform: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        # 128 + the signal's number, as a shell reports a process the signal ended.
        print("medideform: cancelled", file=sys.stderr)
        return 128 + getattr(exc, "signum", 2)


def sub_names(parser: argparse.ArgumentParser) -> list[str]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return list(action.choices)
    return []


if __name__ == "__main__":
    sys.exit(main())
