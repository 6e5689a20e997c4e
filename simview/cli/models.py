"""CLI for the models stage: ``simview weights list``."""

from __future__ import annotations

import argparse
import json
from typing import Any


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add this stage's subcommands."""
    p = sub.add_parser("weights", help="encoder weight files (list what is present)")
    wsub = p.add_subparsers(dest="weights_command", metavar="ACTION")
    lp = wsub.add_parser(
        "list",
        help="each encoder, its expected weights file and whether it is present",
        description="Weights are looked up in $SIMVIEW_WEIGHTS, then ~/.cache/simview/weights "
        "(effnet-lite0 also in its PyPI package). Nothing is downloaded.",
    )
    lp.add_argument("--json", action="store_true", help="one JSON object per encoder")
    lp.set_defaults(func=_weights_list)

    def show_help(args: argparse.Namespace) -> int:
        p.print_help()
        return 2

    p.set_defaults(func=show_help)


def _weights_list(args: argparse.Namespace) -> int:
    # torch-heavy: imported when the command runs, not when the CLI parses its arguments
    from simview.models.registry import DEFAULT_ENCODER, ENCODERS, encoder_names
    from simview.models.weights import find_weights, weights_dirs

    rows: list[dict[str, Any]] = []
    for name in encoder_names():
        spec = ENCODERS.get(name).weights
        path = find_weights(spec)
        rows.append(
            {
                "encoder": name,
                "default": name == DEFAULT_ENCODER,
                "file": spec.filename,
                "present": path is not None,
                "path": str(path) if path else None,
                "source": spec.source,
            }
        )
    if args.json:
        for r in rows:
            print(json.dumps(r))
        return 0
    print("searched: " + ", ".join(str(d) for d in weights_dirs()))
    wn = max(len(r["encoder"]) for r in rows) + 2
    wf = max(len(r["file"]) for r in rows) + 2
    for r in rows:
        state = "present" if r["present"] else "missing"
        where = r["path"] if r["present"] else f"get it from {r['source']}"
        tag = " (default)" if r["default"] else ""
        print(f"{r['encoder']:<{wn}}{r['file']:<{wf}}{state:<9}{where}{tag}")
    return 0
