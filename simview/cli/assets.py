"""CLI for the furniture libraries: ``simview assets fetch | list``."""

from __future__ import annotations

import argparse
from functools import partial
from pathlib import Path

_ROOT_HELP = "assets root (default: $SIMVIEW_ASSETS or ~/.cache/simview/assets)"


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add this stage's subcommands."""
    p = sub.add_parser("assets", help="fetch and list the Sweet Home 3D furniture libraries")
    ss = p.add_subparsers(dest="assets_command", metavar="SUBCOMMAND")

    f = ss.add_parser(
        "fetch",
        help="put the libraries into $SIMVIEW_ASSETS (default ~/.cache/simview/assets)",
    )
    f.add_argument(
        "--from",
        dest="from_dir",
        type=Path,
        default=None,
        help="directory of .sh3f files (or the package's .deb) to copy instead of apt-get",
    )
    f.add_argument("--root", type=Path, default=None, help=_ROOT_HELP)
    f.set_defaults(func=_fetch)

    ls = ss.add_parser("list", help="libraries, models per SimView category, licenses")
    ls.add_argument("--root", type=Path, default=None, help=_ROOT_HELP)
    ls.set_defaults(func=_list)

    p.set_defaults(func=partial(_print_help, p))


def _print_help(parser: argparse.ArgumentParser, args: argparse.Namespace) -> int:
    """``simview assets`` without a subcommand: its help, exit status 2."""
    parser.print_help()
    return 2


def _fetch(args: argparse.Namespace) -> int:
    from simview.scene.assets.fetch import fetch_library, library_dir

    files = fetch_library(args.from_dir, args.root)
    total = sum(f.stat().st_size for f in files) / 1e6
    print(f"wrote {len(files)} furniture libraries ({total:.0f} MB) to {library_dir(args.root)}")
    return 0


def _list(args: argparse.Namespace) -> int:
    from simview.scene.assets.library import open_library

    lib = open_library(args.root)
    print(f"libraries in {lib.directory}")
    for L in lib.libraries:
        print(f"  {L.name:<18} {len(L.entries):>4} models  {L.license}")
    print("models per SimView category (goal categories first)")
    goals = lib.goal_counts()
    for cat, n in goals.items():
        print(f"  {cat:<14} {n:>3}")
    for cat, n in lib.counts().items():
        if cat not in goals:
            print(f"  {cat:<14} {n:>3}")
    return 0
