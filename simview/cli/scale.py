"""Flags shared by the commands that can run past one machine: ``--ray``, ``--device``."""

from __future__ import annotations

import argparse
import os
from typing import Any

#: ``--ray`` given without an address: start Ray on this machine.
LOCAL = "local"


def add_ray_flags(p: argparse.ArgumentParser) -> None:
    """``--ray [ADDRESS]``, ``--ray-cpus`` and ``--device`` (docs/scale.md)."""
    g = p.add_argument_group("past one machine (docs/scale.md)")
    g.add_argument(
        "--ray",
        nargs="?",
        const=LOCAL,
        default=None,
        metavar="ADDRESS",
        help="run every (home, stage) as a Ray task: on the cluster at ADDRESS (HOST:PORT of "
        "its head, or 'auto'), or, with no address, on a Ray started here",
    )
    g.add_argument(
        "--ray-cpus",
        type=int,
        default=None,
        metavar="N",
        help="CPUs (and torch threads) per Ray task (default: this machine's torch threads; "
        "the sequential run's count gives its exact numbers)",
    )
    g.add_argument(
        "--device",
        default=None,
        choices=("auto", "cpu", "cuda"),
        help="where models run (embedding, fine-tuning, verification; default auto: CUDA when "
        "present)",
    )


def apply_device(args: argparse.Namespace) -> None:
    """Check ``--device`` here (one line when CUDA is asked for and absent) and pass it on."""
    if getattr(args, "device", None) is None:
        return
    # torch; imported when the command runs. SIMVIEW_DEVICE carries it to every model stage
    from simview.models.device import DEVICE_ENV, resolve_device

    resolve_device(args.device)
    os.environ[DEVICE_ENV] = args.device


def make_runner(args: argparse.Namespace) -> Any:
    """The Ray runner asked for (joined before anything is written), or None."""
    if getattr(args, "ray_cpus", None) is not None and args.ray is None:
        from simview.errors import SimViewError

        raise SimViewError("--ray-cpus needs --ray")
    if getattr(args, "ray", None) is None:
        return None
    from simview.eval.cluster import RayRunner  # torch and Ray; imported when used

    if args.ray_cpus is not None and args.ray_cpus < 1:
        from simview.errors import SimViewError

        raise SimViewError(f"--ray-cpus must be >= 1, got {args.ray_cpus}")
    return RayRunner.connect(None if args.ray == LOCAL else args.ray, args.ray_cpus)
