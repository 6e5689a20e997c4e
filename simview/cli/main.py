"""The ``simview`` command: one thin subcommand per stage.

Each stage's module in :mod:`simview.cli` exposes ``register(subparsers)``, which adds its
subcommands with ``set_defaults(func=...)``; a handler parses, calls one library function and
prints. Library imports happen inside handlers so ``simview --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys
from collections.abc import Sequence
from typing import NoReturn

from simview import __version__
from simview.errors import SimViewError

#: CLI modules, in the order their commands are listed.
MODULES = (
    "scene",
    "assets",
    "observe",
    "models",
    "memory",
    "pipeline",
    "train",
    "evaluate",
    "data",
    "mapping",
    "nav",
    "serve",
)


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose usage errors are one line (``--help`` still shows the usage)."""

    def error(self, message: str) -> NoReturn:
        """Print ``PROG: error: MESSAGE (see PROG --help)`` to stderr and exit with 2."""
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser with every stage's subcommands."""
    p = OneLineParser(
        prog="simview",
        description="SimView: find the exact object instance a person photographed.",
    )
    p.add_argument("--version", action="version", version=f"simview {__version__}")
    p.add_argument("-v", "--verbose", action="store_true", help="debug logging")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for name in MODULES:
        mod = importlib.import_module(f"simview.cli.{name}")
        mod.register(sub)
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI; returns the process exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.WARNING,
        format="%(levelname)s %(name)s: %(message)s",
    )
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from simview.perf import tune_malloc

    tune_malloc()
    try:
        rc = args.func(args)
    except SimViewError as e:
        print(f"simview {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"simview {args.command}: interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
