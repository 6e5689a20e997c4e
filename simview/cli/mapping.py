"""CLI for the mapping stage: ``simview map`` (posed RGB-D frames → instance map)."""

from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add this stage's subcommands."""
    p = sub.add_parser(
        "map",
        help="fuse posed RGB-D frames into a class-agnostic instance map (HM3D layout)",
        description="Fuse posed RGB-D frames (observe-frames layout: rgb/, depth/, poses, "
        "intrinsics.json) into a coloured TSDF, extract the mesh, take floors, walls and "
        "ceilings apart, segment the rest into objects and write NAME.glb, NAME.semantic.glb "
        "and NAME.semantic.txt (docs/mapping.md).",
    )
    p.add_argument("frames", type=Path, metavar="FRAMES_DIR")
    p.add_argument("--out", type=Path, required=True, metavar="SCENE_DIR")
    p.add_argument("--voxel", type=float, default=0.03, help="voxel edge in metres (0.03)")
    p.add_argument(
        "--max-depth", type=float, default=4.0, help="ignore depth beyond this, metres (4.0)"
    )
    p.add_argument(
        "--keyframe-distance",
        type=float,
        default=0.55,
        help="skip a frame within this many metres and 20 degrees of a fused one (0.55; 0 = all)",
    )
    p.add_argument("--stride", type=int, default=1, help="consider every N-th frame (1)")
    p.add_argument(
        "--convention", choices=("opencv", "opengl"), default="opencv", help="pose camera axes"
    )
    p.add_argument("--world", choices=("yup", "zup"), default="yup", help="pose world up axis")
    p.add_argument(
        "--depth-scale",
        type=float,
        default=1000.0,
        help="depth units per metre (1000 = mm; TUM RGB-D 5000)",
    )
    p.add_argument("--name", default=None, help="scene name (default: the frames folder's)")
    p.add_argument("--overwrite", action="store_true", help="replace a previous built map")
    p.set_defaults(func=_map)


def _map(args: argparse.Namespace) -> int:
    from simview.data.frames import FramesConfig
    from simview.mapping.build import MapConfig, build_map
    from simview.mapping.fusion import FusionConfig

    cfg = MapConfig(
        fusion=FusionConfig(
            voxel=args.voxel,
            max_depth=args.max_depth,
            stride=args.stride,
            keyframe_distance=args.keyframe_distance,
            frames=FramesConfig(
                convention=args.convention, world=args.world, depth_scale=args.depth_scale
            ),
        ),
        name=args.name,
    )
    res = build_map(args.frames, args.out, cfg, overwrite=args.overwrite)
    print(res.line())
    return 0
