"""CLI for the data stage: ``import miro|objectpi``, ``observe-frames``.

Also the pieces other stages' CLIs mount: :func:`add_scannet_parser` (``scene import scannet``)
and :func:`add_iin_argument` / :func:`run_iin` (``queries --from-iin``).
"""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add this stage's subcommands."""
    imp = sub.add_parser(
        "import",
        help="import a multi-view object set (MIRO, ObjectPI) as observation directories",
        description="Import a multi-view object set; labels are instances.",
    )
    isub = imp.add_subparsers(dest="dataset", metavar="DATASET", required=True)
    for name, layout in (
        ("miro", "SRC/<category>/<name>_<instance>_<view>.png"),
        ("objectpi", "SRC/{train,eval}/<category>/<instance>/*"),
    ):
        p = isub.add_parser(
            name, help=f"{name}: {layout}", description=f"Import {name} ({layout})."
        )
        p.add_argument("src", type=Path, metavar="SRC", help="dataset root")
        p.add_argument(
            "--out", type=Path, required=True, metavar="OBS_DIR", help="output directory"
        )
        p.add_argument(
            "--split",
            choices=("views", "instances", "none"),
            default="views",
            help="views: half of each instance's views per part; instances: split the objects; "
            "none: one directory (default: views -> OBS_DIR/train and OBS_DIR/test)",
        )
        p.add_argument("--seed", type=int, default=0, help="seed of the split (default 0)")
        p.add_argument(
            "--overwrite", action="store_true", help="replace a previous import in --out"
        )
        p.set_defaults(func=_run_import)

    p = sub.add_parser(
        "observe-frames",
        help="crop the labelled objects out of recorded robot frames",
        description="Recorded frames (rgb/, poses.txt|poses.json, intrinsics.json, optional "
        "depth/) + a labelled scene -> an observation directory like `simview explore`'s.",
    )
    p.add_argument("frames", type=Path, metavar="FRAMES_DIR")
    p.add_argument("--scene", type=Path, required=True, metavar="SCENE_DIR", help="labelled map")
    p.add_argument("--out", type=Path, required=True, metavar="OBS_DIR")
    p.add_argument(
        "--masks", type=Path, metavar="DIR", help="16-bit instance-id PNGs instead of ray casting"
    )
    p.add_argument(
        "--convention",
        choices=("opencv", "opengl"),
        default="opencv",
        help="camera axes of the poses: opencv (+z forward, y down; TUM/ScanNet) or opengl "
        "(-z forward, y up; habitat) (default opencv)",
    )
    p.add_argument(
        "--world",
        choices=("yup", "zup"),
        default="yup",
        help="up axis of the poses' world: yup (the scene's frame) or zup (ScanNet) (default yup)",
    )
    p.add_argument(
        "--depth-tolerance", type=float, default=0.10, metavar="M", help="metres (default 0.10)"
    )
    p.add_argument(
        "--depth-scale",
        type=float,
        default=1000.0,
        help="depth units per metre (default 1000 = mm; TUM: 5000)",
    )
    p.add_argument("--min-area", type=int, default=400, help="minimum mask pixels (default 400)")
    p.add_argument(
        "--min-side", type=int, default=24, help="minimum box side in pixels (default 24)"
    )
    p.add_argument(
        "--skip-categories",
        type=_csv,
        default=("wall", "floor", "ceiling", "door", "unknown"),
        help="comma list of categories never cropped (default wall,floor,ceiling,door,unknown)",
    )
    p.add_argument(
        "--up", choices=("y", "z"), default="y", help="up axis of the scene files (HM3D: z)"
    )
    p.add_argument(
        "--overwrite", action="store_true", help="replace a previous run's outputs in --out"
    )
    p.set_defaults(func=_run_frames)


def _csv(text: str) -> tuple[str, ...]:
    return tuple(t.strip() for t in text.split(",") if t.strip())


def _run_import(args: argparse.Namespace) -> int:
    from simview.data import multiview

    fn = multiview.import_miro if args.dataset == "miro" else multiview.import_objectpi
    out = fn(args.src, args.out, split=args.split, seed=args.seed, overwrite=args.overwrite)
    parts = ["."] if args.split == "none" else ["train", "test"]
    for part in parts:
        d = out / part
        print(f"{args.dataset}: {_count(d)} crops -> {d.resolve()}")
    return 0


def _count(obs_dir: Path) -> int:
    from simview.observe.table import read_table  # an observation or a query directory

    return int(read_table(obs_dir).num_rows)


def _run_frames(args: argparse.Namespace) -> int:
    from simview.data.frames import FramesConfig, observe_frames
    from simview.observe.crops import CropConfig

    cfg = FramesConfig(
        convention=args.convention,
        world=args.world,
        depth_tolerance=args.depth_tolerance,
        depth_scale=args.depth_scale,
        crops=CropConfig(
            skip_categories=args.skip_categories, min_area=args.min_area, min_side=args.min_side
        ),
    )
    out = observe_frames(
        args.frames,
        args.scene,
        args.out,
        masks_dir=args.masks,
        cfg=cfg,
        up=args.up,
        overwrite=args.overwrite,
    )
    print(f"observe-frames: {_count(out)} crops -> {out}")
    return 0


def add_scannet_parser(import_sub: argparse._SubParsersAction) -> argparse.ArgumentParser:  # type: ignore[type-arg]
    """Add ``scannet SRC_DIR --out SCENE_DIR`` to the ``scene import`` subparsers."""
    p = import_sub.add_parser(
        "scannet",
        help="ScanNet scan (<scan>_vh_clean_2.ply + segs + aggregation) -> HM3D-layout scene",
        description="Convert one ScanNet scan directory (z up) to a SimView scene (y up).",
    )
    p.add_argument("src", type=Path, metavar="SRC_DIR", help="scans/<scan> directory")
    p.add_argument("--out", type=Path, required=True, metavar="SCENE_DIR")
    p.add_argument("--scan", help="scan id when SRC_DIR holds several")
    p.set_defaults(func=run_scannet)
    return p


def run_scannet(args: argparse.Namespace) -> int:
    """Handler of ``scene import scannet``."""
    from simview.data.scannet import import_scannet

    out = import_scannet(args.src, args.out, scan=args.scan)
    print(f"scene import scannet: scene -> {Path(out).resolve()}")
    return 0


def add_iin_argument(queries_parser: argparse.ArgumentParser) -> None:
    """Add ``--from-iin EPISODES.json.gz`` and ``--up y|z`` to the ``queries`` parser."""
    queries_parser.add_argument(
        "--from-iin",
        type=Path,
        metavar="EPISODES",
        help="render the goal images of a habitat InstanceImageNav content file (.json.gz) "
        "instead of sampling query poses",
    )
    queries_parser.add_argument(
        "--up",
        choices=("y", "z"),
        default="y",
        help="with --from-iin: up axis of the scene files (real HM3D glbs: z)",
    )


def run_iin(args: argparse.Namespace) -> int:
    """Handler of ``queries SCENE_DIR --from-iin EPISODES --out DIR``.

    Reads ``args.scene``, ``args.from_iin``, ``args.out`` and, when present, ``args.overwrite``
    and ``args.up``.
    """
    from simview.data.iin import IINQueryConfig, queries_from_iin

    cfg = IINQueryConfig(up=getattr(args, "up", "y") or "y")
    out = queries_from_iin(
        args.scene, args.from_iin, args.out, cfg, overwrite=bool(getattr(args, "overwrite", False))
    )
    print(f"queries --from-iin: {_count(out)} queries -> {out}")
    return 0
